"""Deep ensembles of weight estimators: M estimator runs that differ only in their seed.

An ensemble directory holds ``ensemble.json`` (``{"kind": "ensemble", "members": ["member-0", ...]}``,
paths relative to it) and one ``learn.train estimator`` run per member. Train one:

    python -m learn.ensemble --data DIR --autoencoder runs/ae --out runs/ens --members 5 --epochs 30

It runs ``learn.train estimator`` once per member with ``--init-seed`` 0..M-1 (the other options passed
on unchanged) into ``OUT/member-K``; an interrupted ensemble resumes member by member (a finished member is
kept, an unfinished one resumes from its ``last.safetensors``; a finished one without it, as restored
from a run-folder checkpoint, is kept as it is). Members share the training split (the
autoencoder's), so their disagreement is the estimator's own uncertainty, not a different split's.

:class:`EnsembleModel` is a :class:`noodlesim.estimator.EnsembleEstimator`: ``score`` gives the pooled
mixture's mean and standard deviation, ``score_members`` each member's Gaussian, which the ``robust``
policy reads. ``noodlesim bench --run ENSEMBLE_DIR`` loads it through :func:`learn.runs.load_weight_model`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from learn.runs import RunError, WeightModel, run_complete

ENSEMBLE_FILE = "ensemble.json"


def is_ensemble(path: str | Path) -> bool:
    """Whether ``path`` holds an ``ensemble.json``."""
    return (Path(path) / ENSEMBLE_FILE).is_file()


def member_runs(path: str | Path) -> list[Path]:
    """The member run directories of the ensemble at ``path``, in order."""
    root = Path(path)
    try:
        spec = json.loads((root / ENSEMBLE_FILE).read_text())
    except (OSError, ValueError) as e:
        raise RunError(f"--run: {root / ENSEMBLE_FILE} is not readable ({e})") from e
    if spec.get("kind") != "ensemble" or not spec.get("members"):
        raise RunError(f"--run: {root / ENSEMBLE_FILE} names no members")
    return [root / m for m in spec["members"]]


class EnsembleModel:
    """M :class:`~learn.runs.WeightModel` members; a crop's code is the tuple of the members' codes
    (one encode per member: members trained end to end have encoders of their own)."""

    def __init__(self, members: list[WeightModel]):
        if not members:
            raise ValueError("members: an ensemble needs at least one member")
        crops = {(m.crop_px, m.crop_side_m) for m in members}
        if len(crops) > 1:
            raise ValueError(f"members: trained on different crop geometries (px, m): {sorted(crops)}")
        self.members = members
        self.crop_px, self.crop_side_m = members[0].crop_px, members[0].crop_side_m

    @classmethod
    def from_dir(cls, path: str | Path, which: str = "best") -> EnsembleModel:
        """The ensemble at ``path``: its member runs' :class:`~learn.runs.WeightModel` at checkpoint
        ``which``."""
        return cls([WeightModel.from_run(run, which) for run in member_runs(path)])

    def encode(self, rgb: np.ndarray, depth_m: np.ndarray) -> _Codes:
        """Crops (B, H, W, 3) or (H, W, 3) uint8 and (B, H, W) or (H, W) m (H = W = the members' ``crop_px``)
        -> codes indexable by crop: ``codes[i : i + 1]``."""
        return _Codes([m.encode(rgb, depth_m) for m in self.members])

    def score_members(self, code: _Codes, actions) -> tuple[np.ndarray, np.ndarray]:
        """Each member's (mean_g, std_g) of the (N, 4) actions ((N, 2) do for members without ``use_xy``): two
        (M, N) arrays."""
        out = [m.score(c, actions) for m, c in zip(self.members, code.codes)]
        return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])

    def score(self, code: _Codes, actions) -> tuple[np.ndarray, np.ndarray]:
        """The equal-weight mixture's mean and standard deviation (members' variance plus the spread of
        their means), (N,) each, in grams."""
        return mixture(*self.score_members(code, actions))


def mixture(means: np.ndarray, stds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The equal-weight mixture of M Gaussians per row, from (M, N) means and standard deviations (g):
    its mean and standard deviation, (N,) each (the members' variance plus the spread of their means)."""
    return means.mean(axis=0), np.sqrt((stds**2).mean(axis=0) + means.var(axis=0))


class _Codes:
    """The members' codes of a batch of crops; slicing slices every member's."""

    def __init__(self, codes: list):
        self.codes = codes

    def __getitem__(self, index) -> _Codes:
        return _Codes([c[index] for c in self.codes])

    def __len__(self) -> int:
        return len(self.codes[0])

    @property
    def shape(self) -> tuple:
        return (len(self),)


def train_ensemble(argv: list[str] | None = None) -> int:
    """The command line above: trains the members one after another (resumable)."""
    from learn.train import main as train_main

    ap = argparse.ArgumentParser(
        description="Trains a deep ensemble of weight estimators (learn.train estimator, --init-seed 0..M-1).",
        epilog="Other options are passed to learn.train estimator unchanged (e.g. --epochs, --end-to-end).",
    )
    ap.add_argument("--out", type=Path, required=True, help="ensemble directory")
    ap.add_argument("--members", type=int, default=5, help="members (initialisation seeds 0..M-1); default 5")
    args, rest = ap.parse_known_args(argv)
    if args.members < 1:
        ap.error("--members: must be >= 1")
    if "--init-seed" in rest:
        ap.error("--init-seed: the members' initialisation seeds are 0..M-1")
    args.out.mkdir(parents=True, exist_ok=True)
    names = [f"member-{k}" for k in range(args.members)]
    spec_path = args.out / ENSEMBLE_FILE
    if spec_path.is_file() and json.loads(spec_path.read_text()).get("members") != names:
        ap.error(f"--members: {spec_path} holds another ensemble ({spec_path.read_text().strip()})")
    spec_path.write_text(json.dumps({"kind": "ensemble", "members": names}, indent=2) + "\n")
    for k, name in enumerate(names):
        run = args.out / name
        resume = (run / "last.safetensors").is_file()
        if not resume and run_complete(run):
            # finished, its optimiser state dropped (a run folder restored from experiments/data_checkpoint.py)
            print(f"learn.ensemble: {run} finished already (no last.safetensors to resume): kept", flush=True)
            code = 0
        else:
            code = train_main(["estimator", "--out", str(run), "--init-seed", str(k), *(["--resume"] * resume), *rest])
        if code != 0:
            return code
        first, this = (json.loads((args.out / n / "split.json").read_text()) for n in (names[0], name))
        if this != first:  # e.g. the dataset grew while the members trained: they would not be one model
            print(
                f"learn.ensemble: {run} was trained on another split than {args.out / names[0]} "
                f"({this.get('n_train')} vs {first.get('n_train')} training samples): did the dataset change "
                "while the members trained? Train an ensemble on rows that stay put (experiments/estimator_study.py "
                "freezes the dataset it starts with).",
                file=sys.stderr,
            )
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(train_ensemble())
