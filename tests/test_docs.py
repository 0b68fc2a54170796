"""The docs stay true: docs/api.md against the code, and README.md and docs/ against files
a user does not have.

docs/api.md has one ``## <dotted path>`` section per object. In a section, a line
`` `Name(a, b=1)` `` gives the constructor's or the function's signature; a bullet
``- `name(a, b=1)`, `other`: text`` names methods (with their parameters) and attributes;
a table row ``| `field` | `default` | ... |`` names a dataclass field and its default.
The tests check both ways: every public method and attribute of each object is named in
its section (or in the section of a documented base class it inherits from), and every
name the page gives exists, with the parameters and defaults shown.
"""
import ast
import dataclasses
import importlib
import inspect
import math
import os
import re
import shutil
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
API = os.path.join(ROOT, "docs", "api.md")
# Sections of api.md that describe no single object (and are not checked).
NOT_OBJECTS = {"The kernels"}
# The objects the page must cover.
REQUIRED_SECTIONS = {
    "hdpg.HDPG", "hdpg.HDPGConfig", "hdpg.callbacks", "hdpg.callbacks.BaseCallback",
    "hdpg.callbacks.CallbackList", "hdpg.callbacks.FunctionCallback",
    "hdpg.callbacks.SB3Callback", "hdpg.callbacks.ProgressBarCallback",
    "hdpg.callbacks.CSVLogger", "hdpg.callbacks.CheckpointCallback",
    "hdpg.callbacks.EvalCallback", "hdpg.evaluate.evaluate", "hdpg.evaluate.EvalResult",
    "hdpg.errors", "hdpg.env.make_env",
}
CODE_SPAN = re.compile(r"`([A-Za-z_]\w*)(?:\((.*?)\))?`")


# ---------------------------------------------------------------- the page
def _resolve(path):
    """The object a dotted path names (a module, or an attribute of one)."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            obj = getattr(obj, name)
        return obj
    raise ImportError(path)


def _bullet_heads(lines):
    """The text of each bullet up to its first ': ' outside backticks (the names it
    defines), joined over continuation lines."""
    heads, current = [], None
    for line in lines + [""]:
        if line.startswith("- "):
            if current is not None:
                heads.append(current)
            current = line[2:]
        elif current is not None and line.startswith("  ") and line.strip():
            current += " " + line.strip()
        else:
            if current is not None:
                heads.append(current)
            current = None
    out = []
    for text in heads:
        ticks = 0
        for i, ch in enumerate(text):
            ticks += ch == "`"
            if ch == ":" and ticks % 2 == 0 and text[i + 1:i + 2] in (" ", ""):
                out.append(text[:i])
                break
        else:
            out.append(text)
    return out


def parse_api():
    """{section title: {"signature": params text or None, "names": {name: params text
    or None}, "fields": {name: default text}}}."""
    with open(API, encoding="utf-8") as f:
        text = f.read()
    sections = {}
    for chunk in re.split(r"^## ", text, flags=re.M)[1:]:
        title, _, body = chunk.partition("\n")
        title = title.strip()
        lines = body.split("\n")
        last = title.split(".")[-1]
        sig = None
        for line in lines:
            m = re.fullmatch(r"`" + re.escape(last) + r"\((.*)\)`", line.strip())
            if m:
                sig = m.group(1)
                break
        names = {}
        for head in _bullet_heads(lines):
            for m in CODE_SPAN.finditer(head):
                names[m.group(1)] = m.group(2)
        fields = {}
        for line in lines:
            m = re.match(r"\| `(\w+)` \| `(.*?)` \|", line)
            if m:
                fields[m.group(1)] = m.group(2)
        sections[title] = dict(signature=sig, names=names, fields=fields)
    return sections


SECTIONS = parse_api()
OBJECT_SECTIONS = {t: s for t, s in SECTIONS.items() if t not in NOT_OBJECTS}


# ------------------------------------------------------------ the objects
def _sample_instances(tmp_path):
    """One instance of each documented class, for its instance attributes."""
    from hdpg import HDPG, HDPGConfig, callbacks
    from hdpg.evaluate import EvalResult
    model = HDPG("Pendulum-v1", dim=16, update_every=64)
    path = os.path.join(str(tmp_path), "m.npz")
    model.save(path)
    loaded = HDPG.load(path)
    model.close()
    return {
        "hdpg.HDPG": [model, loaded],
        "hdpg.HDPGConfig": [HDPGConfig()],
        "hdpg.callbacks.BaseCallback": [callbacks.BaseCallback()],
        "hdpg.callbacks.CallbackList": [callbacks.CallbackList([])],
        "hdpg.callbacks.FunctionCallback": [callbacks.FunctionCallback(lambda m, s: None)],
        "hdpg.callbacks.SB3Callback": [callbacks.SB3Callback(None)],
        "hdpg.callbacks.ProgressBarCallback": [callbacks.ProgressBarCallback()],
        "hdpg.callbacks.CSVLogger": [callbacks.CSVLogger(None)],
        "hdpg.callbacks.CheckpointCallback": [callbacks.CheckpointCallback("x.npz")],
        "hdpg.callbacks.EvalCallback": [callbacks.EvalCallback()],
        "hdpg.evaluate.EvalResult": [EvalResult((1.0,), (1,), (False,))],
    }


def _public(names):
    return {n for n in names if not n.startswith("_")}


def _class_names(cls, instances):
    """Public names of a class and of its instances."""
    names = _public(dir(cls))
    for obj in instances:
        names |= _public(vars(obj))
    return names


def _inherited_from_documented(title, cls, instances, all_instances):
    """Names ``cls`` gets unchanged from a base class that has a section of its own."""
    out = set()
    for base in cls.__mro__[1:]:
        # the section names the class where it is imported from (hdpg.callbacks
        # re-exports hdpg.basecallback's), not necessarily where it is defined
        base_title = next((t for t in OBJECT_SECTIONS if _resolve(t) is base), None)
        if base_title is None:
            continue
        for n in _class_names(base, all_instances.get(base_title, [])):
            if getattr(base, n, None) is getattr(cls, n, None):
                out.add(n)
    return out


def _module_names(module):
    """Public names a module defines: its functions, classes and constants (not what it
    imports)."""
    out = set()
    for n, obj in vars(module).items():
        if n.startswith("_") or inspect.ismodule(obj):
            continue
        if (inspect.isclass(obj) or inspect.isroutine(obj)) \
                and getattr(obj, "__module__", None) != module.__name__:
            continue
        out.add(n)
    return out


def _documented(title):
    s = OBJECT_SECTIONS[title]
    return set(s["names"]) | set(s["fields"])


def test_api_page_has_a_section_for_every_object():
    missing = sorted(REQUIRED_SECTIONS - set(OBJECT_SECTIONS))
    assert not missing, f"docs/api.md has no section for {missing}"
    for title in OBJECT_SECTIONS:
        _resolve(title)  # every section names an object that exists


def test_api_page_names_every_public_method_and_attribute(tmp_path):
    instances = _sample_instances(tmp_path)
    problems = []
    for title in sorted(OBJECT_SECTIONS):
        obj = _resolve(title)
        if inspect.ismodule(obj):
            own = {n for n in _module_names(obj) if f"{title}.{n}" not in OBJECT_SECTIONS}
        elif inspect.isclass(obj):
            own = _class_names(obj, instances.get(title, [])) \
                - _inherited_from_documented(title, obj, instances.get(title, []), instances)
        else:
            continue  # a function: its signature is checked below
        missing = sorted(own - _documented(title))
        if missing:
            problems.append(f"{title}: {', '.join(missing)}")
    assert not problems, "not named in docs/api.md (add them): " + "; ".join(problems)


def _split_params(text):
    """'a, b=1, **kw' -> [('a', None), ('b', '1'), ('**kw', None)]."""
    out, depth, cur = [], 0, ""
    for ch in text + ",":
        if ch == "," and depth == 0:
            if cur.strip():
                name, eq, default = cur.strip().partition("=")
                out.append((name.strip(), default.strip() if eq else None))
            cur = ""
            continue
        depth += ch in "([{"
        depth -= ch in ")]}"
        cur += ch
    return out


def _value(text):
    try:
        return ast.literal_eval(text)
    except ValueError:
        return eval(text, {"__builtins__": {}}, {"inf": math.inf})  # e.g. -inf


def _check_signature(where, func, text):
    """Problems between a documented parameter list and the code's."""
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return [f"{where}: documented with parameters but not callable"]
    actual = []
    for p in sig.parameters.values():
        if p.name in ("self", "cls"):
            continue
        star = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        actual.append((star + p.name, p.default))
    shown = _split_params(text)
    if [n for n, _ in shown] != [n for n, _ in actual]:
        return [f"{where}: documented ({', '.join(n for n, _ in shown)}), "
                f"code ({', '.join(n for n, _ in actual)})"]
    problems = []
    for (name, doc_default), (_, default) in zip(shown, actual):
        has_default = default is not inspect.Parameter.empty
        if (doc_default is not None) != has_default:
            problems.append(f"{where}: {name} default shown {doc_default!r}, code "
                            f"{default if has_default else 'none'!r}")
        elif has_default and _value(doc_default) != default:
            problems.append(f"{where}: {name}={doc_default} documented, code {default!r}")
    return problems


def test_every_name_on_the_api_page_exists_with_its_parameters(tmp_path):
    instances = _sample_instances(tmp_path)
    problems = []
    for title, section in sorted(OBJECT_SECTIONS.items()):
        obj = _resolve(title)
        if section["signature"] is not None:
            problems += _check_signature(title, obj, section["signature"])
        elif not inspect.ismodule(obj):
            problems.append(f"{title}: no signature line")
        for name, params in section["names"].items():
            found = hasattr(obj, name) or any(name in vars(i)
                                               for i in instances.get(title, []))
            if not found:
                problems.append(f"{title}.{name}: does not exist")
            elif params is not None:
                problems += _check_signature(f"{title}.{name}", getattr(obj, name), params)
    assert not problems, "docs/api.md is wrong: " + "; ".join(problems)


def test_api_page_gives_every_config_field_with_its_default():
    from hdpg import HDPGConfig
    shown = OBJECT_SECTIONS["hdpg.HDPGConfig"]["fields"]
    fields = {f.name: f.default for f in dataclasses.fields(HDPGConfig)}
    assert sorted(shown) == sorted(fields)
    wrong = {k: v for k, v in shown.items() if _value(v) != fields[k]}
    assert not wrong, f"defaults in docs/api.md differ from HDPGConfig: {wrong}"


# ------------------------------------------------ README.md and docs/
def _doc_files():
    files = [os.path.join(ROOT, "README.md")]
    for folder, _, names in os.walk(os.path.join(ROOT, "docs")):
        files += [os.path.join(folder, n) for n in sorted(names) if n.endswith(".md")]
    return files


@pytest.mark.parametrize("path", _doc_files(), ids=lambda p: os.path.relpath(p, ROOT))
def test_docs_cite_no_spec_and_no_issue_number(path):
    """SPEC.md is not in the repository and a user has no issue tracker: the docs state
    what they mean (docs/algorithm.md, "The contract")."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    bad = []
    for pattern in (r"\bSPEC\b", r"\bissues?\s*#?\s*\d+", r"(?<![\w&])#\d+\b"):
        for m in re.finditer(pattern, text, flags=re.I if "issue" in pattern else 0):
            line = text.count("\n", 0, m.start()) + 1
            bad.append(f"line {line}: {m.group(0)!r}")
    assert not bad, f"{os.path.relpath(path, ROOT)} cites " + ", ".join(bad)


@pytest.mark.parametrize("path", _doc_files(), ids=lambda p: os.path.relpath(p, ROOT))
def test_relative_links_in_docs_resolve(path):
    with open(path, encoding="utf-8") as f:
        text = f.read()
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        if not os.path.exists(os.path.join(os.path.dirname(path), target.split("#")[0])):
            broken.append(target)
    assert not broken, f"{os.path.relpath(path, ROOT)}: broken links {broken}"


# ------------------------------------------------ paths named in code and docs
# A repository path as prose and comments name it: tests/test_x.py, hdpg/foo.py, csrc/x.h,
# docs/x.md, bench/x.py. Globs (csrc/*.c) and placeholders (tests/test_<name>.py) are not
# paths. A line that names a commit (7 to 40 hex digits with a letter among them, or
# "commit 1234567") is history and may name a file that is gone.
REPO_PATH = re.compile(r"(?<![\w./-])((?:tests|hdpg|cli|csrc|docs|bench)/[\w./-]*?\w"
                       r"\.(?:py|pyx|pxd|pxi|c|h|md|toml|json|sh))(?![\w*<{])")
COMMIT = re.compile(r"\b(?:commit\s+[0-9a-f]{7,40}|(?=[0-9]*[a-f])(?=[a-f]*[0-9])[0-9a-f]{7,40})\b")
NAMING_DIRS = ["hdpg", "cli", "csrc", "bench"]
NAMING_EXTS = (".py", ".pyx", ".pxd", ".pxi", ".c", ".h", ".md")


def _naming_files():
    files = _doc_files() + [os.path.join(ROOT, "CONTRIBUTING.md")]
    for top in NAMING_DIRS:
        for folder, dirs, names in os.walk(os.path.join(ROOT, top)):
            dirs[:] = sorted(d for d in dirs if d not in ("results", "build", "__pycache__"))
            files += [os.path.join(folder, n) for n in sorted(names)
                      if n.endswith(NAMING_EXTS) and not _generated(os.path.join(folder, n))]
    return files


def _generated(path):
    """A C file Cython wrote from a .pyx beside it."""
    return path.endswith(".c") and os.path.exists(path[:-2] + ".pyx")


def missing_paths(text):
    """(line number, path) for each repository path named in text that does not exist."""
    missing = []
    for number, line in enumerate(text.splitlines(), 1):
        if COMMIT.search(line):
            continue
        for name in REPO_PATH.findall(line):
            # the CLI's sources are shipped as hdpg.cli: hdpg/cli/x.py names cli/x.py
            alias = "cli/" + name[len("hdpg/cli/"):] if name.startswith("hdpg/cli/") else name
            if not (os.path.exists(os.path.join(ROOT, name))
                    or os.path.exists(os.path.join(ROOT, alias))):
                missing.append((number, name))
    return missing


def test_missing_paths_finds_a_named_file_that_is_gone():
    assert missing_paths("see tests/test_nowhere.py and csrc/hdpg.h") == [
        (1, "tests/test_nowhere.py")]
    assert missing_paths("removed tests/test_nowhere.py in 0123abc") == []
    assert missing_paths("tests/test_nowhere.py, gone since commit 8442199") == []
    assert missing_paths("tests/test_nowhere.py, 1500000 steps") == [(1, "tests/test_nowhere.py")]
    assert missing_paths("tests/test_*.py and tests/test_<name>.py, csrc/*.c") == []


@pytest.mark.parametrize("path", _naming_files(), ids=lambda p: os.path.relpath(p, ROOT))
def test_every_path_named_in_code_and_docs_exists(path):
    with open(path, encoding="utf-8") as f:
        missing = missing_paths(f.read())
    assert not missing, f"{os.path.relpath(path, ROOT)} names files that do not exist: " + \
        ", ".join(f"line {n}: {name}" for n, name in missing)


# ------------------------------------------------ tests that cannot fail
def literal_asserts(source):
    """Line numbers of asserts whose test is a string literal (always true if not empty)."""
    return [node.lineno for node in ast.walk(ast.parse(source))
            if isinstance(node, ast.Assert)
            and (isinstance(node.test, ast.JoinedStr)
                 or (isinstance(node.test, ast.Constant)
                     and isinstance(node.test.value, (str, bytes))))]


def test_literal_asserts_finds_a_string_literal():
    assert literal_asserts('assert "x in y"\nassert f"{a}"\nassert x == "y"\nassert False') \
        == [1, 2]


def test_no_test_asserts_a_literal():
    tests = os.path.join(ROOT, "tests")
    bad = []
    for name in sorted(os.listdir(tests)):
        if name.endswith(".py"):
            with open(os.path.join(tests, name), encoding="utf-8") as f:
                bad += [f"tests/{name}:{n}" for n in literal_asserts(f.read())]
    assert not bad, "asserts of a string literal (always true): " + ", ".join(bad)


def test_readme_starts_with_the_two_setup_commands():
    """CI runs the second command; both stay exactly as they are, first in the README."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    assert blocks[:2] == [
        "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && "
        "hdpg train --env Walker2d-v4 --dim 1500\n",
        'python3 -m venv .venv && . .venv/bin/activate && pip install ".[test]" && pytest\n',
    ]


# ------------------------------------- the shell blocks, run in order as written
# README.md and these pages: every ```sh block, line by line, in one fresh folder per
# page that holds what a clone has and the commands use (csrc/, bench/), through bash.
# Small budgets: `hdpg train` runs through a wrapper that cuts the step counts (below)
# and `make ... STEPS=N` runs 1500 steps; nothing else is changed. Skipped: the set-up
# parts (venv, pip install, pytest: what these tests are run by), commands whose tools
# are not installed (the arm toolchain, QEMU), bench/bench_embedded.py (minutes; its
# own tests), and --video (rendering; tests/test_video.py renders).
SHELL_DOCS = ["README.md", "docs/getting-started.md", "docs/custom-envs.md", "docs/embedding.md"]

TRAIN_BUDGET = '''#!{python}
"""hdpg, with `hdpg train`'s and `hdpg tune`'s steps cut: N >= 100000 -> N // 500,
10000 < N < 100000 -> N // 10 (custom-envs.md's 30000 -> 3000), the default 1M -> 2000;
a cut run collects 1000 steps per update unless the command says otherwise; a study
runs at most 2 trials."""
import sys

from hdpg.cli.main import main

if __name__ == "__main__":  # hdpg tune --jobs spawns processes that import this
    args = sys.argv[1:]
    if args[:1] == ["tune"] and "--trials" in args:
        i = args.index("--trials") + 1
        args[i] = str(min(int(args[i]), 2))
    if args[:1] in (["train"], ["tune"]):
        names = ("--steps", "-n", "--n-timesteps")
        at = [i for i, a in enumerate(args) if a in names]
        cut = True
        if at:
            n = int(args[at[-1] + 1])
            new = n // 500 if n >= 100_000 else n // 10 if n > 10_000 else n
            cut = new != n
            args[at[-1] + 1] = str(new)
        else:
            args += ["--steps", "2000"]
        if cut and args[0] == "train" and "--update-every" not in args:
            args += ["--update-every", "1000"]
    sys.exit(main(args))
'''


def _shell_lines(path):
    """The commands of a page's ```sh blocks, in order (continuation lines joined)."""
    with open(os.path.join(ROOT, path), encoding="utf-8") as f:
        text = f.read()
    lines = []
    for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
        lines += [l for l in block.replace("\\\n", " ").splitlines() if l.strip()]
    return lines


SETUP = re.compile(r"^\s*(python3 -m venv|\. \.venv/bin/activate|pip install|pytest)\b")


def _runnable(line):
    """The line as run (set-up parts of an && chain dropped), or (None, why)."""
    parts = [p for p in line.split("&&") if not SETUP.match(p)]
    if not parts:
        return None, "set-up"
    if "bench/bench_embedded.py" in line:
        return None, "bench_embedded (minutes)"
    if "--video" in line:
        return None, "rendering"
    tools = [(r"\bm4(-run|-learn)?\b(?!-)|\bm3-learn\b", "arm-none-eabi-gcc"),
             (r"\bm4-(run|learn)\b|\bm3-learn\b", "qemu-system-arm"),
             (r"\bboard16\.bin\b", "arm-none-eabi-gcc"),  # what the skipped m4-learn wrote
             (r"\bboard16\.bin\b", "qemu-system-arm"),
             (r"qemu-aarch64", "qemu-aarch64"),
             (r"qemu-aarch64", "aarch64-linux-gnu-gcc"),  # runs what the cross build made
             (r"aarch64-linux-gnu-gcc", "aarch64-linux-gnu-gcc")]
    for pattern, tool in tools:
        if re.search(pattern, line) and shutil.which(tool) is None:
            return None, f"needs {tool}"
    line = "&&".join(parts).strip()
    return re.sub(r"\bSTEPS=\d+", "STEPS=1500", line), None


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    """A fresh folder per page with what a clone holds that the commands use."""
    import sys

    def make(name):
        root = tmp_path_factory.mktemp(name)
        for folder in ("csrc", "bench"):
            shutil.copytree(os.path.join(ROOT, folder), root / folder,
                            ignore=shutil.ignore_patterns("build*", "__pycache__"))
        bin_dir = root / ".bin"
        bin_dir.mkdir()
        (bin_dir / "hdpg").write_text(TRAIN_BUDGET.format(python=sys.executable))
        (bin_dir / "hdpg").chmod(0o755)
        path = os.pathsep.join([str(bin_dir), os.path.dirname(sys.executable),
                                os.environ["PATH"]])  # `python`: this interpreter's
        env = dict(os.environ, PATH=path, MAKEFLAGS="-j2")
        return root, env
    return make


def _run_page(path, clone):
    root, env = clone(os.path.basename(path).replace(".", "_"))
    if path == "docs/custom-envs.md":  # "Save this as reach_env.py": the page's first step
        with open(os.path.join(ROOT, path), encoding="utf-8") as f:
            code = re.findall(r"```python\n(.*?)```", f.read(), flags=re.S)[0]
        (root / "reach_env.py").write_text(code)
    outputs = []
    for line in _shell_lines(path):
        cmd, _why = _runnable(line)
        if cmd is None:
            continue
        r = subprocess.run(["bash", "-c", f"set -e -o pipefail\n{cmd}"], cwd=root, env=env,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"{path}: `{line}` failed:\n{r.stdout}\n{r.stderr}"
        assert "Traceback" not in r.stderr, f"{path}: `{line}`:\n{r.stderr}"
        outputs.append((line, r.stdout, r.stderr))
    return outputs


@pytest.mark.parametrize("path", SHELL_DOCS)
def test_the_shell_blocks_run_in_order_as_written(path, clone):
    outputs = _run_page(path, clone)
    assert outputs, f"{path}: no command ran"
    if path == "docs/getting-started.md":
        _check_getting_started_samples(outputs)


def _sample_blocks(path):
    """The fenced blocks without a language (sample outputs), in order."""
    with open(os.path.join(ROOT, path), encoding="utf-8") as f:
        lines = f.read().splitlines()
    blocks, lang, body = [], None, []
    for line in lines:
        if line.startswith("```"):
            if lang is None:
                lang, body = line[3:].strip(), []
            else:
                if lang == "":
                    blocks.append("\n".join(body))
                lang = None
        elif lang is not None:
            body.append(line)
    return blocks


def _as_pattern(sample):
    """A sample line as a pattern: its timings (elapsed, ETA, steps/s) are the machine's."""
    p = re.escape(sample.strip())
    p = re.sub(r"elapsed\\ \S+?,\\ ETA\\ \S+?\\ \\ \d+\\ steps/s",
               r"elapsed\\ \\S+,\\ ETA\\ \\S+\\ \\ \\d+\\ steps/s", p)
    return re.compile(p)


def _check_getting_started_samples(outputs):
    """Every sample output of getting-started.md is what its command printed: the
    progress line and the final line of the first run, and `hdpg eval`'s line."""
    samples = _sample_blocks("docs/getting-started.md")
    first_run = next(o + e for line, o, e in outputs if "--out runs/hc" in line)
    evaluated = next(o for line, o, _ in outputs if line.startswith("hdpg eval runs/hc"))
    progress, final, eval_line = samples
    assert _as_pattern(progress).search(first_run), (progress, first_run)
    assert final.strip() in first_run.splitlines(), (final, first_run)
    assert eval_line.strip() == evaluated.strip(), (eval_line, evaluated)
    # the prose quotes the resumed run's final line (its best evaluation)
    with open(os.path.join(ROOT, "docs", "getting-started.md"), encoding="utf-8") as f:
        text = f.read()
    quoted = re.search(r"`(; best deterministic eval return\s+\S+ at \d+ steps, in "
                       r"runs/hc/best_model\.npz)`", text)
    assert quoted, "getting-started.md no longer quotes the resumed run's best evaluation"
    resumed = next(o + e for line, o, e in outputs if "--out runs/hc --resume" in line)
    assert " ".join(quoted.group(1).split()) in resumed, (quoted.group(1), resumed)
