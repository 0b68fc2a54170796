"""Re-ranking of an ``hdpg tune`` study (``hdpg tune --rerank K``) on seeds no trial saw.

A study's best on its K seeds is flattered by them: over many trials some point draws
K lucky seeds (the winner's curse). In the HalfCheetah study (docs/experiments.md) the
best of 30 trials on seeds 0-2 was better than the defaults on only 3 of the 7 seeds
after them, and its second on 5. :func:`rerank` trains the best few, and the env's
defaults beside them, on seeds that no trial saw, and :func:`reranking` ranks them on
those seeds alone. Each seed's result is a study user attribute (``rerank:TRIAL:SEED``),
its run folder ``STUDY/trial-NNNN/seed-S`` beside the trial's own, so a killed call
loses no finished seed and the next call trains only the missing ones::

    from hdpg.rerank import rerank
    rows = rerank(spec, top=2, more=5, jobs=2)   # spec: the study's hdpg.tune.TuneSpec
    rows[0]["params"]                            # the re-ranked best
"""
from __future__ import annotations

import sys
from typing import Any, Dict, List, Optional

from .errors import TuneError
from .tune import (TuneSpec, absolute_spec, _import_optuna, EvalReporter, run_tasks,
                   seed_dir, open_storage, text_table, train_seed)


def _rerank_key(number: int, seed: int) -> str:
    return f"rerank:{number}:{seed}"


def rerank_seed(spec: TuneSpec, number: int, params: Dict[str, Any], seed: int):
    """Train trial ``number``'s point on one more seed (into its trial folder) and store
    the result in the study; a ValueError (a point that cannot train) is stored too."""
    callback = EvalReporter()
    tag = {"study": spec.study, "trial": number, "params": params, "rerank": True}
    try:
        result = {"final": train_seed(spec, params, seed, seed_dir(spec, number, seed), tag,
                                      callback),
                  "eval": callback.last_eval}
    except ValueError as e:
        result = {"error": str(e).splitlines()[0] if str(e) else type(e).__name__}
    storage = open_storage(spec.storage)
    storage.set_study_user_attr(storage.get_study_id_from_name(spec.study),
                                _rerank_key(number, seed), result)
    return number, seed, result


def rerank_candidates(study, top: int) -> List[Any]:
    """The ``top`` best finished trials, best first, and the env's defaults trial (when it
    finished and is not among them) last, as the reference."""
    complete = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    best = sorted(complete, key=lambda t: -t.value)[:top]  # stable: ties by trial number
    chosen = {t.number for t in best}
    defaults = [t for t in complete if t.user_attrs.get("defaults") and t.number not in chosen]
    return best + defaults[:1]


def rerank(spec: TuneSpec, top: int, more: int, jobs: int = 1, address: Optional[str] = None,
           log=None) -> List[Dict[str, Any]]:
    """Train the study's ``top`` best finished trials and its defaults trial on ``more``
    seeds each after the study's own (``spec.seeds`` .. ``spec.seeds + more - 1``),
    ``jobs`` runs at a time (processes here, or Ray tasks at ``address``); seeds already
    stored are not trained again. Returns :func:`reranking`."""
    optuna = _import_optuna()
    if top < 1 or more < 1:
        raise TuneError("re-ranking needs at least one trial and one more seed")
    spec = absolute_spec(spec)
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    study = optuna.load_study(study_name=spec.study, storage=open_storage(spec.storage))
    candidates = rerank_candidates(study, top)
    if not candidates:
        raise TuneError(f"study {spec.study!r} has no finished trial to re-rank")
    seeds = range(spec.seeds, spec.seeds + more)
    tasks = [(spec, t.number, dict(t.params), k) for t in candidates for k in seeds
             if _rerank_key(t.number, k) not in study.user_attrs]
    log(f"re-ranking trials {', '.join(str(t.number) for t in candidates)} on seeds "
        f"{seeds[0]}..{seeds[-1]}: {len(tasks)} runs to train")
    for number, seed, result in run_tasks(rerank_seed, tasks, jobs, address):
        got = (f"{result['final']:.1f}" if "final" in result else f"failed: {result['error']}")
        log(f"re-rank: trial {number}, seed {seed}: {got}")
    study = optuna.load_study(study_name=spec.study, storage=open_storage(spec.storage))
    return reranking(study, spec, top, more)


def reranking(study, spec: TuneSpec, top: int, more: int) -> List[Dict[str, Any]]:
    """The re-ranked trials, best first: each with its study value, its objective on the
    study's seeds and on the new ones, ``value`` (the IQM over the new seeds alone, what
    ranks them: the study's seeds chose them, so those flatter them), the IQM over all
    seeds, its worst seed, and how many new seeds it beat the defaults on. A trial with
    a seed missing or failed has no value and comes last."""
    from .report import iqm
    key = "final" if spec.objective == "train" else "eval"
    metric = "final_mean_return_100" if spec.objective == "train" else "eval_return"
    seeds = list(range(spec.seeds, spec.seeds + more))
    rows = []
    for t in rerank_candidates(study, top):
        results = [study.user_attrs.get(_rerank_key(t.number, k)) for k in seeds]
        new = [r.get(key) if r else None for r in results]
        first = list(t.user_attrs.get(metric, []))
        done = all(v is not None for v in new)
        rows.append(dict(number=t.number, defaults=bool(t.user_attrs.get("defaults")),
                         params=dict(t.params), study_value=t.value, study_seeds=first,
                         seeds=seeds, new=new, value=iqm(new) if done else None,
                         all_seeds=iqm(first + new) if done else None,
                         worst=min(first + new) if done else None,
                         failed=[k for k, r in zip(seeds, results) if r and "error" in r]))
    reference = next((r for r in rows if r["defaults"]), None)
    for r in rows:
        if reference is not None and reference["value"] is not None and r["value"] is not None:
            r["beats_defaults"] = sum(a > b for a, b in zip(r["new"], reference["new"]))
    rows.sort(key=lambda r: (r["value"] is None, -(r["value"] or 0)))
    return rows


def format_reranking(rows: List[Dict[str, Any]], spec: TuneSpec) -> str:
    """The re-ranking as a text table, best first; the defaults marked with a *."""
    seeds = rows[0]["seeds"]
    first = f"0..{spec.seeds - 1}" if spec.seeds > 1 else "0"
    new = f"{seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    head = ["trial", f"seeds {first} (study)", f"seeds {new}", f"seeds 0..{seeds[-1]}",
            "worst seed", "beats defaults"]

    def num(v):
        return "" if v is None else f"{v:.1f}"
    body = [[str(r["number"]) + ("*" if r["defaults"] else ""), num(r["study_value"]),
             num(r["value"]) if r["value"] is not None else
             ("failed" if r["failed"] else "unfinished"),
             num(r["all_seeds"]), num(r["worst"]),
             "" if r["defaults"] or "beats_defaults" not in r
             else f"{r['beats_defaults']} of {len(seeds)}"] for r in rows]
    return text_table(head, body)
