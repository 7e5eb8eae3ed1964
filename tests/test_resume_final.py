"""experiments/resume_final.sh in dry runs, and closed_loop_20k.sh waiting for a generation to end."""

import subprocess
import sys
import time
from pathlib import Path

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
SCRIPT = EXPERIMENTS / "resume_final.sh"
REPO = EXPERIMENTS.parent


def _resume(tmp_path, wt, **env):
    env = {"PATH": "/usr/bin:/bin", "DRY_RUN": "1", "NOODLESIM": "/bin/true", "PYTHON": sys.executable, **env}
    args = ["bash", str(SCRIPT), str(wt), str(tmp_path / "data"), str(tmp_path / "runs"), str(tmp_path / "final.log")]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)


def test_the_final_run_starts_from_a_worktree_at_the_commit_with_this_checkouts_environment(tmp_path):
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True)
    res = _resume(tmp_path, tmp_path / "wt", COMMIT="HEAD")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].endswith("worktree prune")  # records of worktrees whose folders are gone
    assert lines[1].endswith(f"worktree add --detach {tmp_path / 'wt'} {head.stdout.strip()}")
    assert f"into {tmp_path / 'runs'} at nice 19; no generation into {tmp_path / 'data'} is running" in lines[2]
    assert lines[3] == (
        f"would run: cd {tmp_path / 'wt'} && env PYTHONPATH={tmp_path / 'wt'} PYTHON={sys.executable} "
        f"NOODLESIM=/bin/true WAIT_FOR_GENERATION=1 nohup nice -n 19 bash experiments/closed_loop_20k.sh "
        f"{tmp_path / 'data'} {tmp_path / 'runs'} >> {tmp_path / 'final.log'} 2>&1 &"
    )
    assert not (tmp_path / "wt").exists() and not (tmp_path / "runs").exists()  # a dry run makes nothing


def test_the_final_run_needs_its_commit_and_refuses_a_worktree_at_another(tmp_path):
    res = _resume(tmp_path, tmp_path / "wt")
    assert res.returncode != 0 and "give the commit of the final run" in res.stderr
    wt = tmp_path / "other"
    git = ["git", "-C", str(wt), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(wt)], check=True)
    subprocess.run(git + ["commit", "-q", "--allow-empty", "-m", "another commit"], check=True)
    res = _resume(tmp_path, wt, COMMIT="HEAD")
    assert res.returncode == 2 and "not at COMMIT HEAD: refused" in res.stderr


def test_a_worktree_folder_deleted_while_git_still_lists_it_is_made_again(tmp_path):
    # a machine that kept the repository's .git/worktrees but not the worktree's folder
    repo, wt = tmp_path / "repo", tmp_path / "wt"
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run(git + ["commit", "-q", "--allow-empty", "-m", "the run's commit"], check=True)
    subprocess.run(git + ["worktree", "add", "-q", "--detach", str(wt), "HEAD"], check=True)
    subprocess.run(["rm", "-rf", str(wt)], check=True)
    pin = f". {EXPERIMENTS / 'pinned_worktree.sh'} && pin_worktree {repo} {wt} HEAD"
    res = subprocess.run(["bash", "-c", pin], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    head = subprocess.run(git + ["rev-parse", "HEAD"], capture_output=True, text=True).stdout
    assert subprocess.run(["git", "-C", str(wt), "rev-parse", "HEAD"], capture_output=True, text=True).stdout == head


def _closed_loop(tmp_path, **env):
    env = {"PATH": "/usr/bin:/bin", "CHECKPOINT": "none", "NOODLESIM": "/bin/false", "PYTHON": "/bin/false", **env}
    args = ["bash", str(EXPERIMENTS / "closed_loop_20k.sh"), str(tmp_path / "data"), str(tmp_path / "runs")]
    return subprocess.run(args, env=env, cwd=REPO, capture_output=True, text=True, timeout=60)


def test_the_final_run_waits_for_the_generation_into_its_data_and_its_saver_then_validates(tmp_path):
    # stand-ins for resume_20k.sh's generation into DATA and its checkpoint saver, which ends after it
    gen, saver = tmp_path / "generate_20k.sh", tmp_path / "checkpoint_every.sh"
    gen.write_text("sleep 1.5\n")
    saver.write_text("sleep 3\n")
    data = str(tmp_path / "data")
    procs = [
        subprocess.Popen(["bash", str(gen), data]),
        subprocess.Popen(["bash", str(saver), "12345", data, "data/20k-test", "900"]),
    ]
    time.sleep(0.3)
    t0 = time.monotonic()
    res = _closed_loop(tmp_path, WAIT_FOR_GENERATION="1", WAIT_POLL_S="0.2")
    waited_s = time.monotonic() - t0
    for p in procs:
        p.wait()
    # NOODLESIM=/bin/false: `noodlesim validate DATA` fails right after the wait, and nothing else runs
    assert res.returncode == 1, res.stderr
    assert f"waiting for the generation into {data} and its checkpoint saver" in res.stdout
    assert "the generation has ended" in res.stdout
    assert waited_s > 2.4  # the saver's end, not the generation's
    assert not (tmp_path / "runs").exists()


def test_a_generation_into_another_dataset_is_not_waited_for(tmp_path):
    fake = tmp_path / "generate_20k.sh"
    fake.write_text("sleep 30\n")
    other = subprocess.Popen(["bash", str(fake), str(tmp_path / "data-other")])
    try:
        time.sleep(0.3)
        res = _closed_loop(tmp_path, WAIT_FOR_GENERATION="1", WAIT_POLL_S="0.2")
    finally:
        other.kill()
        other.wait()
    assert res.returncode == 1 and "waiting" not in res.stdout
    res = _closed_loop(tmp_path)  # WAIT_FOR_GENERATION unset: no process is looked for
    assert res.returncode == 1 and "waiting" not in res.stdout


def test_started_just_after_resume_20k_the_final_run_waits_for_it_to_start_the_generation(tmp_path):
    # resume_20k.sh restores the checkpoint first and starts generate_20k.sh only then (in session 41 the
    # final run, started 2 s after it, saw no generation, went on, and stopped at an incomplete dataset)
    data = tmp_path / "data"
    gen, resume = tmp_path / "generate_20k.sh", tmp_path / "resume_20k.sh"
    gen.write_text("sleep 6\n")
    resume.write_text(f"sleep 1.5\nbash {gen} $2 &\n")
    proc = subprocess.Popen(["bash", str(resume), str(tmp_path / "wt-20k"), str(data), str(tmp_path / "gen.log")])
    try:
        time.sleep(0.3)
        t0 = time.monotonic()
        res = _resume(tmp_path, tmp_path / "wt", COMMIT="HEAD", RESUME_POLL_S="0.2")
        waited_s = time.monotonic() - t0
    finally:
        proc.wait()
        subprocess.run(["pkill", "-f", f"generate_20k.sh {data}"])
    assert res.returncode == 0, res.stderr
    assert f"resume_20k.sh is restoring and restarting the generation into {data}: waiting" in res.stdout
    assert f"the dataset is still generating into {data}: the run waits for it to end" in res.stdout
    assert waited_s >= 1.0
    res = _resume(tmp_path, tmp_path / "wt", COMMIT="HEAD", WAIT_FOR_GENERATION="")  # off: nothing waited for
    assert res.returncode == 0 and "resume_20k.sh" not in res.stdout
