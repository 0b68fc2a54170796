"""Hyperparameter files: HDPGConfig values by env, in TOML (rl-zoo3's hyperparams/*.yml).

One format, three uses: the package ships ``hyperparams.toml`` beside this module
(the per-env defaults that ``hdpg train`` applies and prints), ``hdpg tune --out
FILE`` writes the best trial of a study as one, and ``hdpg train --hyperparams
FILE`` reads one::

    # comments say where the values come from
    [Walker2d]                      # an env family: Walker2d-v4, Walker2d-v5, ...
    reward_scale = "return_std"
    update_every = 1000

    [HalfCheetah-v4]                # one exact env id: wins over its family's table
    lr = 0.0003

The readers take a ``check(values, where)`` that refuses what is not a
hyperparameter (:func:`hdpg.config.check_values`: every key an HDPGConfig field,
every value in that field's domain), so a typo or a value out of range fails when
the file is read, naming the file and the table. This module knows the format
only; it imports nothing of hdpg. The other source of ``key:value`` pairs is
rl-zoo3's command-line spelling (``--hyperparams lr:3e-4``): :func:`parse_items`.
"""
from __future__ import annotations

import ast
import json
import os
import re
import sys
from typing import Any, Callable, Dict, Iterable, Optional, Tuple

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - the dependency tomli stands in before Python 3.11
    import tomli as tomllib

SHIPPED = os.path.join(os.path.dirname(os.path.abspath(__file__)), "hyperparams.toml")

Tables = Dict[str, Dict[str, Any]]
Check = Optional[Callable[[Dict[str, Any], str], Dict[str, Any]]]


class HyperparamsError(ValueError):
    """A hyperparameter file or item that cannot be used; the message names it."""


def env_family(env_id: Optional[str]) -> Optional[str]:
    """'Walker2d' for 'Walker2d-v4' (and for 'gymnasium/Walker2d-v5' and
    'module:Walker2d-v4')."""
    if not env_id:
        return None
    return env_id.rpartition(":")[2].split("/")[-1].split("-v")[0]


def parse(text: str, source: str = "<string>") -> Dict[str, Any]:
    """A TOML document's contents (HyperparamsError naming ``source`` when it is not TOML);
    hdpg tune's space files are read so too."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise HyperparamsError(f"{source} is not TOML: {e}") from None


def read_document(path: str) -> Dict[str, Any]:
    """:func:`parse` of the file at ``path`` (HyperparamsError when it cannot be read)."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise HyperparamsError(f"cannot read {path}: {getattr(e, 'strerror', None) or e}") \
            from None
    return parse(text, path)


def tables_of(doc: Dict[str, Any], source: str, check: Check = None) -> Tables:
    """The tables of a parsed hyperparameter file, each passed through ``check``."""
    tables = {}
    for name, values in doc.items():
        if not isinstance(values, dict):
            raise HyperparamsError(f"{source}: {name!r} is not a table; write the values "
                                   f"under [ENV] (an env id or family)")
        tables[name] = check(dict(values), f"{source} [{name}]") if check else dict(values)
    return tables


def loads(text: str, source: str = "<string>", check: Check = None) -> Tables:
    """The tables of a hyperparameter file's text, each passed through ``check``."""
    return tables_of(parse(text, source), source, check)


def read(path: str, check: Check = None) -> Tables:
    """The tables of the hyperparameter file at ``path``, each passed through ``check``
    (HyperparamsError when it cannot be read or does not hold tables)."""
    return tables_of(read_document(path), path, check)


def lookup(tables: Tables, env_id: Optional[str]) -> Tuple[Optional[str], Dict[str, Any]]:
    """``(table name, values)`` for ``env_id``: the table of the exact id (without a
    ``module:`` prefix), else that of its family, else ``(None, {})``."""
    if not env_id:
        return None, {}
    exact = env_id.rpartition(":")[2]
    for name in (exact, exact.split("/")[-1], env_family(env_id)):
        if name in tables:
            return name, dict(tables[name])
    return None, {}


def parse_items(items: Iterable[str], check: Check = None) -> Dict[str, Any]:
    """rl-zoo3's ``--hyperparams`` items, ``key:value``, into values; a value is a
    Python literal (a number, True, a quoted string) where it parses as one, else the
    text (``reward_scale:return_std``)."""
    out, items = {}, list(items)
    for item in items:
        key, sep, text = item.partition(":")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise HyperparamsError(f"{item!r}: expected key:value or a hyperparameter file")
        try:
            value = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError):
            value = text.strip()
        out[key] = value
    return check(out, " ".join(items)) if check else out


_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # 0.0003, 1e-05, inf: all TOML floats
    if isinstance(v, str):
        return json.dumps(v)
    raise HyperparamsError(f"cannot write {v!r} to a hyperparameter file")


def dumps(tables: Tables, header: str = "") -> str:
    """The text of a hyperparameter file: ``header`` as comment lines, then the tables."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    for name, values in tables.items():
        if lines:
            lines.append("")
        lines.append(f"[{name if _BARE.match(name) else json.dumps(name)}]")
        lines.extend(f"{k} = {_value(v)}" for k, v in values.items())
    return "\n".join(lines) + "\n"
