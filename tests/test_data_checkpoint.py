"""experiments/data_checkpoint.py on a hand-made dataset folder and a throwaway git repository."""

import hashlib
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest


def _shard(root, name, i, payload: bytes, sidecar=True):
    (root / name / "data").mkdir(parents=True, exist_ok=True)
    (root / name / "meta" / "shards").mkdir(parents=True, exist_ok=True)
    (root / name / "data" / f"shard-{i:06d}.parquet").write_bytes(payload)
    if sidecar:
        side = {"rows": 1, "sha256": hashlib.sha256(payload).hexdigest()}
        (root / name / "meta" / "shards" / f"shard-{i:06d}.json").write_text(json.dumps(side))


@pytest.fixture
def repo(tmp_path):
    r = tmp_path / "repo"
    subprocess.run(["git", "init", "-q", str(r)], check=True)
    return r


@pytest.fixture
def data(tmp_path):
    d = tmp_path / "DATA"
    _shard(d, "main", 0, b"shard zero")
    _shard(d, "main", 1, b"shard one")
    (d / "main" / "meta" / "info.json").write_text('{"seed": 0}\n')
    (d / "main" / "piles").mkdir()
    (d / "main" / "piles" / "pile-000000.npz").write_bytes(b"\x00pile bytes\xff")
    # what a checkpoint leaves out: a writer's temporary file, a lock, the sidecar of an unwritten shard
    (d / "main" / "data" / ".shard-000002.parquet.abc.tmp").write_bytes(b"half a shard")
    (d / "main" / ".locks").mkdir()
    (d / "main" / ".locks" / "pile-000000.lock").write_text("")
    (d / "main" / "meta" / "shards" / "shard-000002.json").write_text('{"sha256": "0"}')
    return d


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


KEPT = {
    "main/data/shard-000000.parquet",
    "main/data/shard-000001.parquet",
    "main/meta/shards/shard-000000.json",
    "main/meta/shards/shard-000001.json",
    "main/meta/info.json",
    "main/piles/pile-000000.npz",
}


def test_a_restore_gives_back_the_complete_files_byte_for_byte(experiment, repo, data, tmp_path):
    ck = experiment("data_checkpoint")
    commit = ck.save(data, repo, "data/t")
    assert commit is not None
    assert (
        "2 shards"
        in subprocess.run(
            ["git", "-C", str(repo), "log", "-1", "--format=%s", "data/t"], capture_output=True, text=True, check=True
        ).stdout
    )
    out = tmp_path / "restored"
    written, same, differ = ck.restore(out, repo, "data/t")
    assert (written, same, differ) == (len(KEPT), 0, [])
    original = _files(data)
    assert _files(out) == {k: original[k] for k in KEPT}
    assert ck.restore(out, repo, "data/t") == (0, len(KEPT), [])  # a second restore writes nothing


def test_a_save_is_additive_and_saves_nothing_twice(experiment, repo, data, tmp_path):
    ck = experiment("data_checkpoint")
    first = ck.save(data, repo, "data/t")
    assert ck.save(data, repo, "data/t") is None
    _shard(data, "main", 2, b"shard two")  # the unwritten shard is complete now
    (data / "main" / "piles" / "pile-000000.npz").unlink()  # gone from DATA, kept in the branch
    second = ck.save(data, repo, "data/t")
    parents = subprocess.run(["git", "-C", str(repo), "rev-parse", f"{second}^"], capture_output=True, text=True)
    assert parents.stdout.strip() == first
    out = tmp_path / "restored"
    ck.restore(out, repo, "data/t")
    assert (out / "main" / "data" / "shard-000002.parquet").read_bytes() == b"shard two"
    assert (out / "main" / "piles" / "pile-000000.npz").exists()


def test_a_corrupt_shard_is_refused_and_no_branch_is_made(experiment, repo, data):
    ck = experiment("data_checkpoint")
    (data / "main" / "data" / "shard-000001.parquet").write_bytes(b"shard 0ne")
    with pytest.raises(ck.CheckpointError, match=r"main/data/shard-000001.parquet: sha256 .* \(corrupt shard\)"):
        ck.save(data, repo, "data/t")
    assert ck._tip(repo, "data/t") is None


def test_a_shard_without_its_sidecar_is_refused(experiment, repo, data):
    ck = experiment("data_checkpoint")
    _shard(data, "main", 3, b"no sidecar", sidecar=False)
    with pytest.raises(ck.CheckpointError, match="shard-000003.parquet: its sidecar"):
        ck.save(data, repo, "data/t")


def test_a_changed_complete_file_is_refused_and_the_branch_stays(experiment, repo, data):
    ck = experiment("data_checkpoint")
    first = ck.save(data, repo, "data/t")
    (data / "main" / "piles" / "pile-000000.npz").write_bytes(b"other pile bytes")
    with pytest.raises(ck.CheckpointError, match=r"1 file\(s\) differ .* main/piles/pile-000000.npz"):
        ck.save(data, repo, "data/t")
    assert ck._tip(repo, "data/t") == first


def test_a_restore_leaves_a_differing_local_file_alone_and_fills_the_rest(experiment, repo, data, tmp_path):
    ck = experiment("data_checkpoint")
    ck.save(data, repo, "data/t")
    out = tmp_path / "partial"
    (out / "main" / "meta").mkdir(parents=True)
    (out / "main" / "meta" / "info.json").write_text('{"seed": 1}\n')
    written, same, differ = ck.restore(out, repo, "data/t")
    assert (written, same, differ) == (len(KEPT) - 1, 0, ["main/meta/info.json"])
    assert (out / "main" / "meta" / "info.json").read_text() == '{"seed": 1}\n'
    assert ck.main(["restore", str(out), "--repo", str(repo), "--branch", "data/t"]) == 1


def test_the_cli_names_a_missing_branch(experiment, repo, tmp_path, capsys):
    ck = experiment("data_checkpoint")
    assert ck.main(["restore", str(tmp_path / "x"), "--repo", str(repo), "--branch", "data/none"]) == 1
    assert "no checkpoint branch data/none" in capsys.readouterr().err


def test_a_derived_file_may_change_and_a_differing_one_does_not_fail_a_restore(experiment, repo, data, tmp_path):
    ck = experiment("data_checkpoint")
    (data / "main" / "meta" / "summary.png").write_bytes(b"figure at 2 shards")
    ck.save(data, repo, "data/t")
    (data / "main" / "meta" / "summary.png").write_bytes(b"figure at 3 shards")
    assert ck.save(data, repo, "data/t") is not None  # saved, not refused
    out = tmp_path / "partial"
    (out / "main" / "meta").mkdir(parents=True)
    (out / "main" / "meta" / "summary.png").write_bytes(b"an older figure")
    assert ck.main(["restore", str(out), "--repo", str(repo), "--branch", "data/t"]) == 0
    assert (out / "main" / "meta" / "summary.png").read_bytes() == b"an older figure"
    assert (out / "main" / "data" / "shard-000001.parquet").read_bytes() == b"shard one"


def _run(root, epochs_done, epochs=3, best=True):
    """A learn.train run directory, ``epochs_done`` of ``epochs`` trained."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "config.json").write_text(json.dumps({"kind": "estimator", "train": {"epochs": epochs, "max_steps": 0}}))
    (root / "last.json").write_text(json.dumps({"meta": {"epoch": epochs_done, "step": 10 * epochs_done}}))
    (root / "last.safetensors").write_bytes(b"weights and optimiser state after epoch %d" % epochs_done)
    if best:
        (root / "best.safetensors").write_bytes(b"best weights by epoch %d" % epochs_done)
    (root / "log.csv").write_text("epoch\n" + "".join(f"{e}\n" for e in range(epochs_done)))


def _branch_files(repo, branch):
    ls = subprocess.run(
        ["git", "-C", str(repo), "ls-tree", "-r", "--name-only", branch], capture_output=True, text=True
    )
    return set(ls.stdout.split())


def _subject(repo, branch):
    res = subprocess.run(["git", "-C", str(repo), "log", "-1", "--format=%s", branch], capture_output=True, text=True)
    return res.stdout.strip()


def test_a_training_run_goes_in_once_it_has_finished_and_trials_as_they_come(experiment, repo, tmp_path):
    ck = experiment("data_checkpoint")
    runs = tmp_path / "RUNS"
    _run(runs / "study" / "ae", epochs_done=1)
    _run(runs / "study" / "done", epochs_done=3)
    _run(runs / "study" / "no-best", epochs_done=3, best=False)  # its last.safetensors holds its weights
    (runs / "study" / "done" / "codes.safetensors").write_bytes(b"a frozen-code run's cache of codes")
    (runs / "bench" / "trials").mkdir(parents=True)
    (runs / "bench" / "config.json").write_text('{"policy": "paper"}')  # a config, but no training run
    (runs / "bench" / "trials" / "t010-000.json").write_text('{"lifted_mass_g": 9.5}')
    ck.save(runs, repo, "runs/t")
    assert _branch_files(repo, "runs/t") == {
        "bench/config.json",
        "bench/trials/t010-000.json",
        *(f"study/done/{f}" for f in ("config.json", "last.json", "best.safetensors", "log.csv")),
        *(f"study/no-best/{f}" for f in ("config.json", "last.json", "last.safetensors", "log.csv")),
    }
    assert _subject(repo, "runs/t").endswith("2 finished training runs; left out, still training: study/ae)")
    _run(runs / "study" / "ae", epochs_done=2)  # one more epoch: still nothing new to save
    assert ck.save(runs, repo, "runs/t") is None
    _run(runs / "study" / "ae", epochs_done=3)
    assert ck.save(runs, repo, "runs/t") is not None
    assert {"study/ae/best.safetensors", "study/ae/log.csv"} <= _branch_files(repo, "runs/t")
    out = tmp_path / "restored"
    ck.restore(out, repo, "runs/t")
    assert (out / "study" / "ae" / "best.safetensors").read_bytes() == b"best weights by epoch 3"
    assert not (out / "study" / "ae" / "last.safetensors").exists()
    study = experiment("estimator_study")
    assert study._done(out / "study" / "ae") and study._done(out / "study" / "done")  # not trained again


def test_an_ensemble_keeps_a_restored_finished_member_and_trains_the_rest(tmp_path, monkeypatch):
    import learn.ensemble

    calls = []

    def train(argv):
        calls.append(argv)
        return 0

    monkeypatch.setattr("learn.train.main", train)
    _run(tmp_path / "ens" / "member-0", epochs_done=3)
    (tmp_path / "ens" / "member-0" / "last.safetensors").unlink()  # as restored from a checkpoint
    _run(tmp_path / "ens" / "member-1", epochs_done=1)
    for k in (0, 1, 2):
        (tmp_path / "ens" / f"member-{k}").mkdir(parents=True, exist_ok=True)
        (tmp_path / "ens" / f"member-{k}" / "split.json").write_text('{"n_train": 10}')
    assert learn.ensemble.train_ensemble(["--out", str(tmp_path / "ens"), "--members", "3", "--epochs", "3"]) == 0
    runs = [argv[argv.index("--out") + 1] for argv in calls]
    assert runs == [str(tmp_path / "ens" / "member-1"), str(tmp_path / "ens" / "member-2")]
    assert "--resume" in calls[0] and "--resume" not in calls[1]


def test_a_save_from_a_worktree_writes_the_branch_of_the_shared_repository(experiment, repo, data, tmp_path):
    ck = experiment("data_checkpoint")
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(git + ["commit", "-q", "--allow-empty", "-m", "code"], check=True)
    wt = tmp_path / "wt"
    subprocess.run(["git", "-C", str(repo), "worktree", "add", "-q", "--detach", str(wt)], check=True)
    commit = ck.save(data, wt, "data/t")
    assert ck._tip(repo, "data/t") == commit
    assert _branch_files(repo, "data/t") == KEPT


def _background_saver(repo, data, seconds, every_s, **env):
    """checkpoint_every.sh watching a process that runs ``seconds``; its finished run."""
    script = Path(__file__).resolve().parents[1] / "experiments" / "checkpoint_every.sh"
    watched = subprocess.Popen(["sleep", str(seconds)])
    threading.Thread(target=watched.wait).start()  # reaped when it ends: a zombie would still answer kill -0
    env = {**os.environ, "PYTHON": sys.executable, "REPO": str(repo), "POLL_S": "0.2", **env}
    res = subprocess.run(
        ["bash", str(script), str(watched.pid), str(data), "data/t", str(every_s)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    return res


def test_the_background_saver_saves_while_the_process_runs_and_once_after_it(repo, data):
    res = _background_saver(repo, data, 1.5, 1)
    saves = [line for line in res.stdout.splitlines() if line.endswith(f"save {data} -> data/t")]
    assert len(saves) >= 2  # one or two while it ran (whole seconds), one when it had ended
    results = [line for line in res.stdout.splitlines() if line.startswith("data/t: ")]
    assert results[0].startswith("data/t: saved") and results[-1].startswith("data/t: nothing new")
    assert _branch_files(repo, "data/t") == KEPT


def _git(repo, *args):
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    return subprocess.run(git + list(args), capture_output=True, text=True, check=True).stdout.strip()


def _code_repo(repo):
    (repo / "code.py").write_text("print('code')\n")
    _git(repo, "add", "code.py")
    _git(repo, "commit", "-q", "-m", "code")
    _git(repo, "branch", "-M", "main")


def _main_alone(repo, tmp_path, name):
    """What a new checkout of the project holds: a clone of main alone."""
    clone = tmp_path / name
    subprocess.run(["git", "clone", "-q", "--single-branch", "--branch", "main", str(repo), str(clone)], check=True)
    return clone


def test_an_anchored_checkpoint_survives_a_checkout_of_main_alone(experiment, repo, data, tmp_path):
    ck = experiment("data_checkpoint")
    _code_repo(repo)
    code = _git(repo, "rev-parse", "main")
    tip = ck.save(data, repo, "data/t")
    merge = ck.anchor(repo, "data/t")
    assert _git(repo, "rev-parse", "main") == merge
    assert _git(repo, "rev-parse", f"{merge}^1", f"{merge}^2").split() == [code, tip]
    assert _git(repo, "rev-parse", f"{merge}^{{tree}}") == _git(
        repo, "rev-parse", f"{code}^{{tree}}"
    )  # no file changed
    assert _git(repo, "status", "--porcelain") == ""  # the work tree and index still match main
    assert ck.anchor(repo, "data/t") is None  # main holds the tip already

    clone = _main_alone(repo, tmp_path, "clone")
    assert ck._ref(clone, "refs/heads/data/t") is None and ck._tip(clone, "data/t") == tip
    out = tmp_path / "restored"
    assert ck.restore(out, clone, "data/t") == (len(KEPT), 0, [])
    assert _files(out) == {k: v for k, v in _files(data).items() if k in KEPT}
    _shard(data, "main", 2, b"shard two")  # the chain goes on from the anchored tip
    second = ck.save(data, clone, "data/t")
    assert _git(clone, "rev-parse", f"{second}^") == tip
    assert ck.anchor(clone, "data/t") is not None
    again = _main_alone(clone, tmp_path, "again")
    assert ck._tip(again, "data/t") == second
    assert "main/data/shard-000002.parquet" in _branch_files(again, second)
    assert len(ck.log(again, "data/t").splitlines()) == 2


def test_anchored_checkpoints_that_are_not_one_chain_are_refused(experiment, repo, data, tmp_path):
    ck = experiment("data_checkpoint")
    _code_repo(repo)
    ck.save(data, repo, "data/t")
    ck.anchor(repo, "data/t")
    clone = _main_alone(repo, tmp_path, "clone")
    _shard(data, "main", 2, b"shard two")
    ck.save(data, clone, "data/t")
    ck.anchor(clone, "data/t")
    _shard(data, "main", 3, b"shard three")  # the first machine saves apart from the second
    ck.save(data, repo, "data/t")
    ck.anchor(repo, "data/t")
    _git(repo, "fetch", "-q", str(clone), "main:refs/remotes/clone/main")
    _git(repo, "update-ref", "-d", "refs/heads/data/t")
    with pytest.raises(ck.CheckpointError, match="are not one chain"):
        ck._tip(repo, "data/t")


def test_an_anchor_needs_the_checkpoint_and_the_branch_it_goes_onto(experiment, repo, data, capsys):
    ck = experiment("data_checkpoint")
    _code_repo(repo)
    assert ck.main(["anchor", "--repo", str(repo), "--branch", "data/t"]) == 1
    assert "no checkpoint branch data/t" in capsys.readouterr().err
    ck.save(data, repo, "data/t")
    assert ck.main(["anchor", "--repo", str(repo), "--branch", "data/t", "--onto", "release"]) == 1
    assert "no branch release" in capsys.readouterr().err
    assert ck.main(["anchor", "--repo", str(repo), "--branch", "data/t"]) == 0
    assert "data/t: main anchored" in capsys.readouterr().out


def test_a_restore_with_missing_ok_restores_nothing_where_there_is_no_checkpoint(experiment, repo, tmp_path, capsys):
    ck = experiment("data_checkpoint")
    out = tmp_path / "x"
    assert ck.main(["restore", str(out), "--repo", str(repo), "--branch", "data/none", "--missing-ok"]) == 0
    assert "data/none: no checkpoint yet" in capsys.readouterr().out
    assert not out.exists()


def test_the_background_saver_anchors_into_main_when_asked(repo, data):
    _code_repo(repo)
    res = _background_saver(repo, data, 1, 600, ANCHOR_ONTO="main")
    assert [line for line in res.stdout.splitlines() if line.endswith("anchor data/t -> main")]  # the final one
    assert _git(repo, "rev-parse", "main^2") == _git(repo, "rev-parse", "data/t")
    assert _git(repo, "log", "--format=%s", "main^1") == "code"


def test_a_branch_behind_its_anchor_goes_on_from_the_anchor(experiment, repo, data, tmp_path):
    ck = experiment("data_checkpoint")
    _code_repo(repo)
    first = ck.save(data, repo, "data/t")
    ck.anchor(repo, "data/t")
    clone = _main_alone(repo, tmp_path, "clone")
    _shard(data, "main", 2, b"shard two")
    second = ck.save(data, clone, "data/t")
    ck.anchor(clone, "data/t")
    _git(repo, "fetch", "-q", str(clone), "main")  # the first repository gets main back, its branch behind
    _git(repo, "update-ref", "refs/heads/main", "FETCH_HEAD")
    assert ck._ref(repo, "refs/heads/data/t") == first and ck._tip(repo, "data/t") == second
    _shard(data, "main", 3, b"shard three")
    third = ck.save(data, repo, "data/t")
    assert _git(repo, "rev-parse", f"{third}^") == second and ck._ref(repo, "refs/heads/data/t") == third


def test_an_anchor_that_would_add_more_than_its_budget_is_refused_and_main_stays(experiment, repo, data):
    ck = experiment("data_checkpoint")
    _code_repo(repo)
    code = _git(repo, "rev-parse", "main")
    tip = ck.save(data, repo, "data/t")
    payload = sum(len(v) for k, v in _files(data).items() if k in KEPT)
    added = ck.new_bytes(repo, tip, code)
    assert added >= payload  # the files, plus the trees and the commit that hold them
    with pytest.raises(ck.CheckpointError, match=r"refused: 0\.0 MiB new to main, more than --max-new-mib 1e-05"):
        ck.anchor(repo, "data/t", max_new_mib=1e-5)
    assert _git(repo, "rev-parse", "main") == code
    assert ck.anchor(repo, "data/t", max_new_mib=added / 2**20 + 1e-6) is not None
    assert ck.new_bytes(repo, tip, _git(repo, "rev-parse", "main")) == 0


def test_files_main_holds_through_another_anchor_count_nothing_new(experiment, repo, data, tmp_path):
    """A run folder's view of the dataset (its shards hard-linked, as the estimator study freezes them)
    adds nothing to main once the dataset is anchored: only the run's own files count against the budget."""
    ck = experiment("data_checkpoint")
    _code_repo(repo)
    _shard(data, "main", 2, bytes(range(256)) * 200)  # 51,200 bytes
    ck.save(data, repo, "data/t")
    assert ck.anchor(repo, "data/t") is not None
    runs = tmp_path / "RUNS"
    kept = [p.relative_to(data) for p in data.rglob("*") if p.is_file() and p.relative_to(data).as_posix() in KEPT]
    for rel in [*kept, Path("main/data/shard-000002.parquet"), Path("main/meta/shards/shard-000002.json")]:
        (runs / rel).parent.mkdir(parents=True, exist_ok=True)
        os.link(data / rel, runs / rel)
    own = '{"a run": "of its own"}'
    (runs / "main" / "piles" / "own.json").write_text(own)
    tip = ck.save(runs, repo, "runs/t")
    added = ck.new_bytes(repo, tip, _git(repo, "rev-parse", "main"))
    # the new json, the trees that differ and the commit: not the 51,200-byte shard git already holds
    assert len(own) <= added < 5000


def test_the_background_saver_keeps_to_its_anchor_budget(repo, data):
    _code_repo(repo)
    code = _git(repo, "rev-parse", "main")
    res = _background_saver(repo, data, 1, 600, ANCHOR_ONTO="main", ANCHOR_MAX_NEW_MIB="0")
    assert "anchor of data/t refused" in res.stderr and _git(repo, "rev-parse", "main") == code
