"""experiments/resume_20k.sh in dry runs: the commands it would run, and the worktrees it refuses."""

import subprocess
from pathlib import Path

import noodlesim

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "resume_20k.sh"


def _resume(tmp_path, wt, commit="HEAD", **extra):
    env = {"PATH": "/usr/bin:/bin", "COMMIT": commit, "DRY_RUN": "1", "NOODLESIM": "/bin/true", **extra}
    args = ["bash", str(SCRIPT), str(wt), str(tmp_path / "data"), str(tmp_path / "gen.log")]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)


def test_a_missing_worktree_is_made_at_the_commit_and_its_code_runs(tmp_path):
    head = subprocess.run(["git", "-C", str(SCRIPT.parent), "rev-parse", "HEAD"], capture_output=True, text=True)
    res = _resume(tmp_path, tmp_path / "wt")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].endswith("worktree prune")  # records of worktrees whose folders are gone
    assert lines[1].endswith(f"worktree add --detach {tmp_path / 'wt'} {head.stdout.strip()}")
    assert lines[2].endswith(
        f"restore {tmp_path / 'data'} --repo {SCRIPT.parents[1]} --branch data/20k-HEAD --missing-ok"
    )
    assert "0 complete shards of 800, 2 workers at nice 19" in lines[3]
    assert f"PYTHONPATH={tmp_path / 'wt'} NOODLESIM=/bin/true WORKERS=2 nohup nice -n 19" in lines[4]
    # the pinned commit predates noodlesim pinning numpy's and OpenBLAS's kernels: the script does it
    kernels = f"NPY_DISABLE_CPU_FEATURES='{noodlesim.NUMPY_DISABLED_CPU_FEATURES}' OPENBLAS_CORETYPE=Haswell "
    assert kernels + "PYTHONPATH=" in lines[4] and noodlesim.OPENBLAS_CORE == "Haswell"
    assert lines[4].endswith(f"generate_20k.sh {tmp_path / 'data'} >> {tmp_path / 'gen.log'} 2>&1 &")
    assert lines[5] == (
        f"would checkpoint {tmp_path / 'data'} into branch data/20k-HEAD every 900 s, anchored into main every 3600 s"
    )
    assert not (tmp_path / "wt").exists() and not (tmp_path / "data").exists()  # a dry run makes nothing


def test_the_checkpoint_is_restored_before_the_generation_resumes_branch_or_anchor(tmp_path):
    # the branch may be missing from a new checkout and anchored in main: restore looks for both
    for branch in ("data/20k-some-branch", "data/not-here"):
        res = _resume(tmp_path, tmp_path / "wt", CHECKPOINT=branch, PYTHON="py")
        assert res.returncode == 0, res.stderr
        restore = [line for line in res.stdout.splitlines() if "data_checkpoint.py restore" in line]
        assert restore == [
            f"would run: py {SCRIPT.parent / 'data_checkpoint.py'} restore {tmp_path / 'data'} "
            f"--repo {SCRIPT.parents[1]} --branch {branch} --missing-ok"
        ]


def test_checkpoint_none_neither_restores_nor_saves(tmp_path):
    res = _resume(tmp_path, tmp_path / "wt", CHECKPOINT="none")
    assert res.returncode == 0, res.stderr
    assert "would checkpoint" not in res.stdout and "data_checkpoint.py" not in res.stdout


def test_a_worktree_at_another_commit_is_refused(tmp_path):
    wt = tmp_path / "other"
    git = ["git", "-C", str(wt), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(wt)], check=True)
    subprocess.run(git + ["commit", "-q", "--allow-empty", "-m", "another commit"], check=True)
    res = _resume(tmp_path, wt)
    assert res.returncode == 2
    assert "not at COMMIT HEAD: refused" in res.stderr
