"""Checkpoints a dataset folder into a branch of this git repository, and restores it from there.

A long generation (the 20,000-sample dataset is about 150 worker-hours) runs over many sessions on
machines whose disks may keep only the repository: twice a machine was replaced and every shard outside
the repository was lost. This keeps the complete part of a DATA folder in a branch of the repository's
own object store, without a work tree, an index or a checkout of it:

    python experiments/data_checkpoint.py save DATA --branch data/20k-d73b645
    python experiments/data_checkpoint.py restore DATA --branch data/20k-d73b645
    python experiments/data_checkpoint.py log --branch data/20k-d73b645

- ``save`` commits every complete file under DATA on top of the branch (made if missing): a shard's
  Parquet file only with its sidecar and only when its sha256 matches the sidecar's; no hidden file or
  folder (the writers' temporary files and locks); no sidecar whose shard is unwritten (a resumed
  generation rewrites it). It is additive: files gone from DATA stay in the branch. A generated file
  (a shard, its sidecar, a pile, ``meta/info.json``) that differs from its checkpointed bytes is refused
  (exit 1, the branch untouched): it never changes once complete, so a difference is a determinism bug
  or a corrupt disk, not something to overwrite. Derived files (the ``summarize`` figure, the dataset
  card) are made again from the data and may change; the new bytes are saved.
- ``restore`` writes the branch's files that DATA lacks (atomically) and checks the ones it has: a file
  that differs is left as it is, so nothing already written is lost; a differing generated file makes
  the exit status 1. The restored shards are checked against their sidecars. Run it before resuming a
  generation.
- A folder of training and benchmark runs (``experiments/closed_loop_20k.sh``'s RUNS) is saved the same
  way, except that a ``learn.train`` run still training is left out whole (:func:`left_out_of_runs`):
  its checkpoints change every epoch. It goes in once it has finished, without its
  ``last.safetensors`` (its optimiser state, for resuming it; ``best.safetensors`` holds its weights)
  and without a frozen-code run's ``codes.safetensors`` (a cache, made again where missing).
  The benchmarks' trial files are written once and go in as they come.
- The branch has no history in common with the code, but a new checkout of this project holds main
  alone (session 25 found the branch gone and started the dataset again from zero). ``anchor`` therefore
  makes the branch's tip reachable from main by a merge commit that changes no file of main (main's own
  tree, parents: main and the tip, a ``Data-checkpoint: BRANCH TIP`` trailer), so whatever carries main
  carries the checkpoint too. Where the branch itself is missing, ``save``, ``restore`` and ``log`` take
  the newest anchored tip (:func:`anchored_tip`) and the chain goes on from it:

      python experiments/data_checkpoint.py anchor --branch data/20k-d73b645     # onto main
      python experiments/data_checkpoint.py restore DATA --missing-ok            # a first run: no checkpoint yet

Git's object store keeps each file's bytes once, so a checkpoint costs only the files new since the
last one. The generation itself stays outside the repository.
"""

from __future__ import annotations

import argparse
import io as stdio
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from collections import Counter
from collections.abc import Sequence
from pathlib import Path, PurePosixPath

from noodlesim import io
from noodlesim.dataset.schema import Layout

DEFAULT_BRANCH = "data/20k-d73b645"
IDENTITY = {"user.name": "noodlesim data checkpoint", "user.email": "checkpoint@noodlesim.invalid"}


class CheckpointError(RuntimeError):
    """A checkpoint that would lose or corrupt data; the message names the file."""


# ------------------------------------------------------------------------------------------ files
def _is_shard(rel: PurePosixPath) -> bool:
    return rel.parent.name == "data" and rel.name.startswith("shard-") and rel.suffix == ".parquet"


def _is_sidecar(rel: PurePosixPath) -> bool:
    return rel.parent.name == "shards" and rel.parent.parent.name == "meta" and rel.name.startswith("shard-")


def _index(rel: PurePosixPath) -> int:
    return int(rel.stem.removeprefix("shard-"))


def _sidecar_of(rel: PurePosixPath) -> PurePosixPath:
    """``X/data/shard-N.parquet`` -> ``X/meta/shards/shard-N.json`` (:class:`schema.Layout`)."""
    return PurePosixPath(Layout(Path(rel.parent.parent)).shard_sidecar(_index(rel)).as_posix())


def _shard_of(rel: PurePosixPath) -> PurePosixPath:
    return PurePosixPath(Layout(Path(rel.parent.parent.parent)).shard(_index(rel)).as_posix())


def generated(rel: PurePosixPath) -> bool:
    """Whether ``rel`` is written once by a generation (never changes), not derived from its data."""
    return rel.parent.name in ("data", "piles", "shards") or rel.as_posix().endswith("meta/info.json")


def _check_shard(root: Path, rel: PurePosixPath) -> None:
    """Raises unless ``rel``'s sidecar exists and names its sha256."""
    sidecar = root / _sidecar_of(rel)
    try:
        want = json.loads(sidecar.read_text())["sha256"]
    except (OSError, ValueError, KeyError) as e:
        raise CheckpointError(f"{rel}: its sidecar {_sidecar_of(rel)} is missing or unreadable ({e})") from e
    got = io.sha256_file(root / rel)
    if got != want:
        raise CheckpointError(f"{rel}: sha256 {got[:12]} differs from its sidecar's {want[:12]} (corrupt shard)")


def left_out_of_runs(root: Path) -> tuple[list[PurePosixPath], list[PurePosixPath]]:
    """What of the ``learn.train`` run directories under ``root`` a checkpoint leaves out, relative:
    (the runs still training, whole; of the finished ones, the ``last.safetensors`` of those that have
    a ``best.safetensors``, and every ``codes.safetensors``).

    A run's checkpoints are rewritten every epoch (an autoencoder's ``last.safetensors`` with its
    optimiser state is about 111 MiB, an end-to-end estimator's about 19 MiB), so each save would keep
    another copy: a run goes in once it has finished, and a restored machine trains an unfinished one
    again from its start. A finished run's ``last.safetensors`` serves only to resume it (its optimiser
    state); its weights are ``best.safetensors``, and ``last.json`` says that it finished
    (``learn.runs.run_finished``: the study and ``learn.ensemble`` keep such a run as it is). A
    frozen-code run's ``codes.safetensors`` caches the autoencoder's code of every crop of the dataset
    (4 KiB a sample: 80 MiB at 20,000), keyed by the autoencoder checkpoint's sha256:
    ``learn.train.cached_codes`` makes it again where it is missing."""
    configs = [p for p in sorted(root.rglob("config.json")) if not _hidden(p.relative_to(root))]
    if not configs:
        return [], []
    from learn.runs import is_run, run_finished  # imports torch: only where a config.json exists

    unfinished, regenerable = [], []
    for run in (c.parent for c in configs if is_run(c.parent)):
        rel = PurePosixPath(run.relative_to(root).as_posix())
        if not run_finished(run):
            unfinished.append(rel)
            continue
        if (run / "best.safetensors").is_file():
            regenerable.append(rel / "last.safetensors")
        if (run / "codes.safetensors").is_file():
            regenerable.append(rel / "codes.safetensors")
    return unfinished, regenerable


def _hidden(rel: Path | PurePosixPath) -> bool:
    return any(part.startswith(".") for part in rel.parts)


def complete_files(root: Path, skip: Sequence[PurePosixPath] = ()) -> list[PurePosixPath]:
    """The files of ``root`` a checkpoint holds, relative and sorted, leaving out the files and folders
    ``skip`` (:func:`left_out_of_runs`); raises on a corrupt shard."""
    files = []
    for p in sorted(root.rglob("*")):
        rel = PurePosixPath(p.relative_to(root).as_posix())
        if not p.is_file() or p.is_symlink() or _hidden(rel):
            continue
        if any(rel.is_relative_to(left_out) for left_out in skip):
            continue
        if _is_sidecar(rel) and not (root / _shard_of(rel)).is_file():
            continue
        if _is_shard(rel):
            _check_shard(root, rel)
        files.append(rel)
    return files


def _census(files: list[PurePosixPath], skipped: Sequence[PurePosixPath] = ()) -> str:
    shards = Counter(str(f.parent.parent) for f in files if _is_shard(f))
    parts = ", ".join(f"{name}: {n} shards" for name, n in sorted(shards.items())) or "no shards"
    runs = Counter(str(f.parent) for f in files if f.name == "last.json")
    parts += f", {len(runs)} finished training runs" if runs else ""
    parts += f"; left out, still training: {', '.join(map(str, skipped))}" if skipped else ""
    return f"{len(files)} files ({parts})"


# -------------------------------------------------------------------------------------------- git
def _git(repo: Path, *args: str, env: dict | None = None, input: bytes | None = None) -> bytes:
    res = subprocess.run(["git", "-C", str(repo), *args], input=input, env=env, capture_output=True)
    if res.returncode != 0:
        raise CheckpointError(f"git {' '.join(args[:2])}: {res.stderr.decode().strip()}")
    return res.stdout


def _ref(repo: Path, ref: str) -> str | None:
    res = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "--verify", "-q", f"{ref}^{{commit}}"], capture_output=True, text=True
    )
    return res.stdout.strip() or None


def _tip(repo: Path, branch: str) -> str | None:
    """The newest checkpoint: the branch's tip or its newest anchored tip, whichever holds the other (the
    branch is missing from a new checkout, which holds main alone); raises where they are not one chain."""
    ref, anchored = _ref(repo, f"refs/heads/{branch}"), anchored_tip(repo, branch)
    if ref is None or anchored is None or _is_ancestor(repo, anchored, ref):
        return ref or anchored
    if _is_ancestor(repo, ref, anchored):
        return anchored
    raise CheckpointError(
        f"branch {branch} ({ref[:12]}) and its newest anchor in main ({anchored[:12]}) are not one chain; "
        "restore each into its own folder and compare them"
    )


TRAILER = "Data-checkpoint:"


def anchored_tip(repo: Path, branch: str) -> str | None:
    """The newest checkpoint of ``branch`` that an :func:`anchor` merge made reachable from any ref, or
    None. Raises where two anchored tips are not one chain (two machines saved apart): neither may be
    picked over the other silently."""
    res = subprocess.run(
        ["git", "-C", str(repo), "log", "--all", "--merges", "--format=%B%x00", f"--grep=^{TRAILER} {branch} "],
        capture_output=True,
        text=True,
    )
    tips = []
    for body in res.stdout.split("\0"):
        for line in body.splitlines():
            words = line.split()
            if len(words) == 3 and words[0] == TRAILER and words[1] == branch and words[2] not in tips:
                tips.append(words[2])
    if not tips:
        return None
    newest = tips[0]  # git log lists the newest merge first; it must hold every other tip
    for other in tips[1:]:
        if not _is_ancestor(repo, other, newest):
            raise CheckpointError(
                f"branch {branch}: the anchored checkpoints {newest[:12]} and {other[:12]} are not one chain; "
                f"restore each into its own folder and compare them"
            )
    return newest


def _is_ancestor(repo: Path, a: str, b: str) -> bool:
    res = subprocess.run(["git", "-C", str(repo), "merge-base", "--is-ancestor", a, b], capture_output=True)
    return res.returncode == 0


def _identity(repo: Path) -> list[str]:
    """``-c`` options for a committer where the repository names none (a fresh clone, a test)."""
    res = subprocess.run(["git", "-C", str(repo), "config", "user.email"], capture_output=True, text=True)
    return [] if res.stdout.strip() else [x for k, v in IDENTITY.items() for x in ("-c", f"{k}={v}")]


def save(data: Path, repo: Path, branch: str, message: str = "") -> str | None:
    """Commits DATA's complete files on ``branch``; returns the new commit, or None if nothing is new."""
    data = data.resolve()
    if not data.is_dir():
        raise CheckpointError(f"DATA {data} is not a folder")
    skipped, regenerable = left_out_of_runs(data)
    files = complete_files(data, skipped + regenerable)
    if not files:
        raise CheckpointError(f"DATA {data} holds no complete file to checkpoint")
    parent = _tip(repo, branch)
    git_dir = Path(_git(repo, "rev-parse", "--absolute-git-dir").decode().strip())
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "GIT_INDEX_FILE": str(Path(tmp) / "index"), "GIT_DIR": str(git_dir)}
        env["GIT_WORK_TREE"] = str(data)
        if parent:
            _git(data, "read-tree", parent, env=env)
        paths = b"".join(str(f).encode() + b"\0" for f in files)
        _git(data, "update-index", "--add", "-z", "--stdin", env=env, input=paths)
        tree = _git(data, "write-tree", env=env).decode().strip()
    if parent:
        changed = _git(repo, "diff-tree", "-r", "--name-status", "--no-renames", parent, tree).decode().split("\n")
        modified = [line.split("\t", 1)[1] for line in changed if line[:1] in ("M", "T")]
        modified = [m for m in modified if generated(PurePosixPath(m))]
        if modified:
            raise CheckpointError(
                f"{len(modified)} file(s) differ from their checkpointed bytes, first {modified[0]}: "
                f"a complete file never changes; branch {branch} left at {parent[:12]}"
            )
        if not any(changed):
            return None
    text = message or f"checkpoint of {data.name}: {_census(files, skipped)}"
    cmd = [*_identity(repo), "commit-tree", tree, "-m", text] + (["-p", parent] if parent else [])
    commit = _git(repo, *cmd).decode().strip()
    _git(repo, "update-ref", f"refs/heads/{branch}", commit, _ref(repo, f"refs/heads/{branch}") or "0" * 40)
    return commit


def restore(data: Path, repo: Path, branch: str) -> tuple[int, int, list[str]]:
    """Writes the branch's files DATA lacks; returns (written, already equal, differing paths).

    A differing path is left as it is; the caller fails on the generated ones (:func:`generated`)."""
    tip = _tip(repo, branch)
    if tip is None:
        raise CheckpointError(f"no checkpoint branch {branch} in {repo}")
    written, same, differ = 0, 0, []
    restored_shards = []
    with tarfile.open(fileobj=stdio.BytesIO(_git(repo, "archive", "--format=tar", tip)), mode="r:") as tar:
        for m in tar:
            if not m.isfile():
                continue
            rel = PurePosixPath(m.name)
            if rel.is_absolute() or ".." in rel.parts:
                raise CheckpointError(f"checkpoint member {m.name}: not a relative path inside DATA")
            blob = tar.extractfile(m).read()  # type: ignore[union-attr]
            target = data / rel
            if target.exists():
                if io.sha256_bytes(blob) == io.sha256_file(target):
                    same += 1
                else:
                    differ.append(str(rel))
                continue
            io.atomic_write_bytes(target, blob)
            written += 1
            if _is_shard(rel):
                restored_shards.append(rel)
    for rel in restored_shards:
        _check_shard(data, rel)
    return written, same, differ


def log(repo: Path, branch: str) -> str:
    """The newest checkpoint's history (:func:`_tip`), one ``hash date subject`` line a commit, newest first."""
    tip = _tip(repo, branch)
    if tip is None:
        raise CheckpointError(f"no checkpoint branch {branch} in {repo}")
    return _git(repo, "log", "--format=%h %cI %s", tip).decode()


def new_bytes(repo: Path, tip: str, base: str) -> int:
    """The bytes (uncompressed) of the objects ``tip`` holds that ``base`` does not: what anchoring
    ``tip`` into ``base`` adds to the project's history.

    ``rev-list --objects TIP --not BASE`` alone over-counts: it leaves out only what the trees of the
    commits at the boundary hold, so a file that ``base`` has through another history (the dataset's
    shards, anchored earlier, in a run folder's view of the dataset) would count again. Every object
    reachable from ``base`` is taken out."""

    def ids(*args: str) -> list[str]:
        return [
            line.split(" ", 1)[0] for line in _git(repo, "rev-list", "--objects", *args).decode().split("\n") if line
        ]

    candidates = ids(tip, "--not", base)
    if not candidates:
        return 0
    held = set(ids(base))
    new = "".join(i + "\n" for i in candidates if i not in held)
    if not new:
        return 0
    sizes = _git(repo, "cat-file", "--batch-check=%(objectsize)", input=new.encode()).decode().split()
    return sum(int(n) for n in sizes)


def anchor(repo: Path, branch: str, onto: str = "main", max_new_mib: float | None = None) -> str | None:
    """Makes ``branch``'s tip reachable from the branch ``onto`` by a merge commit with ``onto``'s own
    tree (no file of it changes, its work tree and index stay as they are); returns the merge, or None
    where ``onto`` already holds the tip. ``onto`` moving meanwhile (a commit there) makes it fail, and
    ``onto`` is left as it is. ``max_new_mib``: refused, ``onto`` untouched, where the checkpoint would
    add more than this to ``onto``'s history (one stop of a session may submit at most 512 MiB)."""
    tip = _tip(repo, branch)
    if tip is None:
        raise CheckpointError(f"no checkpoint branch {branch} in {repo}")
    head = _ref(repo, f"refs/heads/{onto}")
    if head is None:
        raise CheckpointError(f"no branch {onto} in {repo} to anchor {branch} onto")
    if _is_ancestor(repo, tip, head):
        return None
    if max_new_mib is not None and (new_mib := new_bytes(repo, tip, head) / 2**20) > max_new_mib:
        raise CheckpointError(
            f"anchor of {branch} refused: {new_mib:.1f} MiB new to {onto}, more than --max-new-mib {max_new_mib:g}; "
            f"{onto} left at {head[:12]}"
        )
    subject = _git(repo, "log", "-1", "--format=%s", tip).decode().strip()
    text = f"data checkpoint: {branch} at {tip[:12]}\n\n{subject}\n\n{TRAILER} {branch} {tip}\n"
    tree = _git(repo, "rev-parse", f"{head}^{{tree}}").decode().strip()
    merge = _git(repo, *_identity(repo), "commit-tree", tree, "-p", head, "-p", tip, "-m", text).decode().strip()
    _git(repo, "update-ref", "-m", f"data checkpoint: anchor {branch}", f"refs/heads/{onto}", merge, head)
    return merge


# -------------------------------------------------------------------------------------------- CLI
def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring); returns 1 on a :class:`CheckpointError` or where ``restore``
    finds a generated file that differs, else 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("command", choices=("save", "restore", "log", "anchor"))
    ap.add_argument("data", nargs="?", type=Path, help="the DATA folder (save, restore)")
    ap.add_argument("--repo", type=Path, default=Path(__file__).resolve().parents[1], help="git repository")
    ap.add_argument("--branch", default=DEFAULT_BRANCH, help=f"checkpoint branch (default {DEFAULT_BRANCH})")
    ap.add_argument("--message", default="", help="commit message of a save (default: a census)")
    ap.add_argument("--onto", default="main", help="the branch an anchor merges the checkpoint into (default main)")
    ap.add_argument(
        "--max-new-mib", type=float, default=None, help="anchor: refuse where it adds more than this many MiB"
    )
    ap.add_argument(
        "--missing-ok", action="store_true", help="restore: no checkpoint yet (no branch, no anchor) restores nothing"
    )
    args = ap.parse_args(argv)
    if args.command in ("save", "restore") and args.data is None:
        ap.error(f"{args.command} needs DATA")
    try:
        if args.command == "save":
            commit = save(args.data, args.repo, args.branch, args.message)
            tip = _tip(args.repo, args.branch) or ""
            print(f"{args.branch}: {'nothing new at ' + tip[:12] if commit is None else 'saved ' + commit[:12]}")
        elif args.command == "restore":
            if args.missing_ok and _tip(args.repo, args.branch) is None:
                print(f"{args.branch}: no checkpoint yet (no branch, no anchor), nothing restored")
                return 0
            written, same, differ = restore(args.data, args.repo, args.branch)
            print(f"{args.branch} -> {args.data}: {written} files written, {same} already equal, {len(differ)} differ")
            bad = [rel for rel in differ if generated(PurePosixPath(rel))]
            for rel in differ:
                kind = "a generated file" if rel in bad else "derived"
                print(f"  differs from the checkpoint ({kind}), left as it is: {rel}", file=sys.stderr)
            return 1 if bad else 0
        elif args.command == "anchor":
            merge = anchor(args.repo, args.branch, args.onto, args.max_new_mib)
            tip = (_tip(args.repo, args.branch) or "")[:12]
            print(
                f"{args.branch}: {args.onto} {'already holds ' + tip if merge is None else 'anchored ' + tip + ' by ' + merge[:12]}"
            )
        else:
            print(log(args.repo, args.branch), end="")
    except CheckpointError as e:
        print(f"data_checkpoint: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
