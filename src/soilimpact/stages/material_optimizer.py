"""The calibration's optimizer (issue 30): optuna's ask-and-tell interface on a journal file.

The sampler is TPE, multivariate (the parameters interact: the bond strength matters only
where the friction lets the column shear), with the constant liar, so that the proposals
of one round, asked together, spread instead of piling on the same point. The journal
(optuna's JournalStorage on a JournalFileBackend) is the optimizer's state on disk: every
ask and tell is appended to it, so a killed calibration resumes where it was. A round's
trials carry the round and the slot as user attributes, and ``ask_round`` returns a round's
existing trials instead of asking again. Kept apart from stages.material_calibration so
that reading the workflow does not import optuna.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import optuna

from soilimpact.stages.config import ConfigError, param_name

STUDY_NAME = "calibrate_material"


def distributions(box: Sequence[Mapping]) -> dict:
    return {
        param_name(e): optuna.distributions.FloatDistribution(
            float(e["low"]), float(e["high"]), log=bool(e["log"])
        )
        for e in box
    }


def open_study(journal_path, section: Mapping, k: int, fp: str) -> optuna.Study:
    """The calibration's optuna study on its journal file, its sampler seeded for round k.
    A journal written for another setup (fingerprint) is refused, naming the file."""
    Path(journal_path).parent.mkdir(parents=True, exist_ok=True)
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal_path))
    )
    sampler = optuna.samplers.TPESampler(
        seed=int(section["seed"]) * 1000 + int(k),
        multivariate=True,
        constant_liar=True,
        n_startup_trials=int(section["n_startup_trials"]),
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=STUDY_NAME,
        storage=storage,
        sampler=sampler,
        direction="minimize",
        load_if_exists=True,
    )
    have = study.user_attrs.get("fingerprint")
    if have is None:
        study.set_user_attr("fingerprint", fp)
    elif have != fp:
        raise ConfigError(
            f"{journal_path}: the optimizer's journal was written for another calibration "
            "setup (base configuration, box or sampler settings changed); delete the "
            "calibrate_material folder or use another outdir"
        )
    return study


def ask_round(study: optuna.Study, box: Sequence[Mapping], k: int, batch: int) -> list[dict]:
    """The ``batch`` proposals of round k: [{trial, slot, params}]. Trials already asked
    for round k (user attributes round, slot) are returned again, never asked twice."""
    have = {}
    for t in study.get_trials(deepcopy=False):
        if t.user_attrs.get("round") == k:
            have[int(t.user_attrs["slot"])] = t
    dist = distributions(box)
    out = []
    for slot in range(batch):
        t = have.get(slot)
        if t is None:
            trial = study.ask(dist)
            trial.set_user_attr("round", k)
            trial.set_user_attr("slot", slot)
            out.append({"trial": trial.number, "slot": slot, "params": dict(trial.params)})
        else:
            out.append({"trial": t.number, "slot": slot, "params": dict(t.params)})
    return out


def tell_evaluations(study: optuna.Study, evaluations: Sequence[Mapping]) -> int:
    """Tell the optimizer each evaluation's objective (once: a finished trial is left as
    it is). Returns the number told now."""
    trials = {t.number: t for t in study.get_trials(deepcopy=False)}
    told = 0
    for ev in evaluations:
        t = trials.get(int(ev["trial"]))
        if t is None:
            raise ValueError(f"trial {ev['trial']} is not in the optimizer's journal")
        if t.state == optuna.trial.TrialState.RUNNING:
            study.tell(int(ev["trial"]), float(ev["objective"]))
            told += 1
    return told


def importance_order(study: optuna.Study, box: Sequence[Mapping]) -> tuple[list[str], str]:
    """The box's parameters by optuna's fANOVA importance over the finished trials, and
    what the order rests on; the box's order where the history is too short for it."""
    names = [param_name(e) for e in box]
    done = [
        t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE
    ]
    if len(done) >= 2:
        try:
            imp = optuna.importance.get_param_importances(study, params=names)
            return sorted(names, key=lambda n: -imp.get(n, 0.0)), "optuna fANOVA importance"
        except (RuntimeError, ValueError):
            pass
    return names, "the box's order (too few evaluations for an importance)"
