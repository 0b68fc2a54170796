"""docs/custom-envs.md, run as written: its env module, `--env module:EnvId` with
`--env-kwargs`, eval and resume with the saved arguments, the Python form, and the
one-line errors of an env id that cannot be found."""
import json
import os
import re
import shlex
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from hdpg import HDPG
from hdpg.cli.main import main
from hdpg.errors import EnvError

DOC = Path(__file__).resolve().parents[1] / "docs" / "custom-envs.md"


def blocks(kind):
    return re.findall(rf"```{kind}\n(.*?)```", DOC.read_text(), re.S)


@pytest.fixture
def reach_module(tmp_path, monkeypatch):
    """The doc's reach_env.py, importable, in a fresh working folder."""
    (tmp_path / "reach_env.py").write_text(blocks("python")[0])
    monkeypatch.chdir(tmp_path)
    # as the `hdpg` script starts: the current folder is not on sys.path (hdpg puts it
    # there for `module:EnvId`, as `python -m` does); the test restores sys.path after
    monkeypatch.setattr(sys, "path", [p for p in sys.path
                                      if os.path.abspath(p or os.curdir) != str(tmp_path)])
    yield tmp_path
    sys.modules.pop("reach_env", None)


def shrink(args):
    """The doc's commands with fewer steps (the same options otherwise)."""
    return [{"30000": "2000", "60000": "3000"}.get(a, a) for a in args]


def test_the_guide_runs_as_written(reach_module):
    commands = [shlex.split(line.replace("\\\n", " "))
                for line in blocks("sh")[0].replace("\\\n", " ").strip().splitlines()]
    assert [c[:2] for c in commands] == [["hdpg", "train"], ["hdpg", "eval"],
                                         ["hdpg", "train"]]
    for args in commands:
        r = CliRunner().invoke(main, shrink(args[1:]) + (["--quiet", "--eval-every", "0"]
                                                         if args[1] == "train" else []))
        assert r.exit_code == 0, (args, r.output)
    cfg = json.loads((reach_module / "runs" / "reach" / "config.json").read_text())
    assert cfg["env_kwargs"] == {"target": 0.5, "dims": 3}
    model = HDPG.load(reach_module / "runs" / "reach" / "model.npz")
    assert model.env_id == "reach_env:Reach-v0" and model.num_timesteps == 3000
    assert model.env_kwargs == {"target": 0.5, "dims": 3}
    assert (model.n, model.m) == (6, 3)  # the resume made the env with the saved dims


def test_the_python_form_runs(reach_module):
    code = blocks("python")[1].replace("30_000", "2_000")
    exec(compile(code, "custom-envs.md", "exec"), {})
    assert HDPG.load(reach_module / "reach.npz").env_kwargs == {"target": 0.5, "dims": 3}


def test_env_kwargs_values_are_typed_as_rl_zoo3_types_them(reach_module):
    from hdpg.cli._options import _env_kwargs
    assert _env_kwargs(None, None, ["a:0.5", "b:3", "c:True", "d:None", "e:'x'", "f:[1, 2]",
                                    "g:text"]) == dict(a=0.5, b=3, c=True, d=None, e="x",
                                                       f=[1, 2], g="text")


def test_errors_of_an_env_id(reach_module):
    r = CliRunner().invoke(main, ["train", "--env", "no_such_module:Reach-v0", "--quiet"])
    assert r.exit_code == 2 and "cannot import 'no_such_module'" in r.output
    r = CliRunner().invoke(main, ["train", "--env", "Reach-v9", "--quiet"])
    assert r.exit_code == 2 and "module:EnvId" in r.output
    r = CliRunner().invoke(main, ["train", "--env", "reach_env:Reach-v0", "--env-kwargs",
                                  "target", "--quiet"])
    assert r.exit_code == 2 and "expected key:value" in r.output
    r = CliRunner().invoke(main, ["train", "--env", "Reach-v0", "--gym-packages", "nope_pkg",
                                  "--quiet"])
    assert r.exit_code == 2 and "cannot import 'nope_pkg'" in r.output
    with pytest.raises(EnvError, match="cannot import"):
        HDPG("no_such_module:Reach-v0")
