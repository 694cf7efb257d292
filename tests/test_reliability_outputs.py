"""Nothing a user owns is destroyed, and one run directory holds one run at a time.

Outputs that are an input (the same path, a symbolic link to it, a hard link, a path through ``..``) are
refused by the real CLI with one ``error:`` line and the input keeps its bytes. The evaluation's clean-up
only removes files inside its own directory that an evaluation wrote. The run-directory lock
(:class:`shapeverse_warp.outputs.RunLock`) refuses a second live process, naming its pid, replaces a lock
of a process that no longer exists, and is released after an exception and after SIGTERM.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_motion_conventions import write_walk_bvh  # noqa: E402

from shapeverse_warp.outputs import (  # noqa: E402
    LOCK_NAME,
    OutputPathError,
    RunLock,
    RunLockedError,
    check_output_path,
    check_outputs,
    read_lock,
)

REPO = Path(__file__).resolve().parents[1]


def run(*argv, cwd=REPO):
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-m", "shapeverse_warp", *argv], capture_output=True, text=True,
                          timeout=240, cwd=cwd, env=env)


def expect_refused(result, *words):
    assert result.returncode == 2, (result.returncode, result.stdout[-1000:], result.stderr[-2000:])
    assert "Traceback" not in result.stderr, result.stderr[-3000:]
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, result.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])


@pytest.fixture()
def bvh(tmp_path):
    path = write_walk_bvh(tmp_path / "walk.bvh", "cmu-motionbuilder")
    return Path(path)


# --- outputs that are inputs ------------------------------------------------------------------------------

def test_info_json_onto_its_own_input_is_refused(bvh):
    before = bvh.read_bytes()
    result = run("motion", "info", str(bvh), "--json", str(bvh))
    expect_refused(result, "--json", str(bvh), "input")
    assert bvh.read_bytes() == before


def test_info_json_through_a_symlink_to_the_input_is_refused(bvh, tmp_path):
    link = tmp_path / "summary.json"
    link.symlink_to(bvh)
    before = bvh.read_bytes()
    result = run("motion", "info", str(bvh), "--json", str(link))
    expect_refused(result, "--json", str(link), str(bvh))
    assert bvh.read_bytes() == before and link.is_symlink()


def test_info_json_onto_a_hard_link_of_the_input_is_refused(bvh, tmp_path):
    hard = tmp_path / "summary.json"
    os.link(bvh, hard)
    before = bvh.read_bytes()
    result = run("motion", "info", str(bvh), "--json", str(hard))
    expect_refused(result, "--json", str(hard))
    assert bvh.read_bytes() == before and os.stat(hard).st_ino == os.stat(bvh).st_ino


def test_info_json_through_a_relative_dotdot_path_is_refused(bvh, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    before = bvh.read_bytes()
    result = run("motion", "info", "../walk.bvh", "--json", "../work/../walk.bvh", cwd=work)
    expect_refused(result, "--json", "../work/../walk.bvh")
    assert bvh.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.bvh", "work"]


def test_info_json_elsewhere_still_works(bvh, tmp_path):
    out = tmp_path / "summary.json"
    result = run("motion", "info", str(bvh), "--json", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    assert out.read_text().startswith("{")


def test_retarget_outputs_onto_the_motion_file_or_each_other_are_refused(bvh, tmp_path):
    before = bvh.read_bytes()
    result = run("motion", "retarget", "--motion", str(bvh), "--usd", str(tmp_path / "sub" / ".." / "walk.bvh"))
    expect_refused(result, "--usd", "--motion")
    assert bvh.read_bytes() == before
    same = tmp_path / "out.usda"
    result = run("motion", "retarget", "--motion", "walk", "--json", str(same), "--usd", str(same))
    expect_refused(result, "--usd", "--json", str(same))
    assert not same.exists()


@pytest.mark.parametrize("command", ["summary", "preview"])
def test_usd_outputs_onto_the_stage_are_refused(tmp_path, command):
    stage = tmp_path / "stage.usda"
    stage.write_text("#usda 1.0\n(\n    upAxis = \"Z\"\n)\n")
    before = stage.read_bytes()
    link = tmp_path / "out.png"
    link.symlink_to(stage)
    flag = "--json" if command == "summary" else "--png"
    result = run("usd", command, str(stage), flag, str(link))
    expect_refused(result, flag, str(link), str(stage))
    assert stage.read_bytes() == before


def test_check_output_path_unit(tmp_path):
    source = tmp_path / "in.bvh"
    source.write_text("data")
    assert check_output_path(tmp_path / "out.json", inputs=[source, None, "walk"]) == tmp_path / "out.json"
    with pytest.raises(OutputPathError, match=r"^--json: .*in\.bvh"):
        check_output_path(tmp_path / "." / "in.bvh", inputs=[source])
    with pytest.raises(OutputPathError, match="--a"):
        check_outputs({"--b": tmp_path / "x.json", "--a": tmp_path / "x.json"})
    assert "\n" not in str(pytest.raises(OutputPathError, check_output_path, source, inputs={"FILE": source}).value)


# --- the evaluation's clean-up ------------------------------------------------------------------------------

def _export_cfg(**export):
    base = {"usd": False, "usd_path": "rollout.usdc", "preview": True, "preview_gif": True, "report": True,
            "theta_sweep": []}
    from shapeverse_warp.settings import ExportConfig, RunSettings

    return RunSettings(export=ExportConfig(**{**base, **export}))


def test_cleanup_never_deletes_a_user_file_named_by_usd_path_outside_the_run_dir(tmp_path):
    from shapeverse_warp.evaluation import _remove_stale_outputs

    out_dir = tmp_path / "run" / "evaluation"
    out_dir.mkdir(parents=True)
    user = tmp_path / "my_scene.usdc"
    user.write_bytes(b"user's stage")
    earlier = out_dir / "rollout.usdc"
    earlier.write_bytes(b"earlier evaluation")
    for usd_path in ("../../my_scene.usdc", str(user)):
        _remove_stale_outputs(out_dir, _export_cfg(usd_path=usd_path))
        assert user.read_bytes() == b"user's stage"
    assert not earlier.exists()  # the evaluation's own default-named stage is still cleaned up


def test_cleanup_keeps_links_and_user_named_files_it_did_not_write(tmp_path):
    from shapeverse_warp.evaluation import _remove_stale_outputs

    out_dir = tmp_path / "evaluation"
    out_dir.mkdir()
    outside = tmp_path / "keep.usdc"
    outside.write_bytes(b"keep")
    (out_dir / "rollout.usdc").symlink_to(outside)  # a link the user made: neither it nor its target goes
    named = out_dir / "scene.usdc"
    named.write_bytes(b"the user's, not an evaluation's")
    removed = _remove_stale_outputs(out_dir, _export_cfg(usd_path="scene.usdc"))
    assert removed == []
    assert outside.read_bytes() == b"keep" and (out_dir / "rollout.usdc").is_symlink() and named.exists()
    # Recorded as written by an earlier evaluation (evaluation.json "files"): then it is stale, and goes.
    (out_dir / "evaluation.json").write_text('{"files": ["scene.usdc", "evaluation.json"]}')
    removed = _remove_stale_outputs(out_dir, _export_cfg(usd_path="scene.usdc"))
    assert removed == [named] and not named.exists() and outside.exists()


def test_evaluation_output_onto_the_checkpoint_is_refused(tmp_path):
    from shapeverse_warp.evaluation import _check_evaluation_outputs

    checkpoint = tmp_path / "model_3.usdc"
    checkpoint.write_bytes(b"weights")
    cfg = _export_cfg(usd=True, usd_path="../model_3.usdc")
    cfg.motion = {"clip": "walk"}
    with pytest.raises(OutputPathError, match=r"^export\.usd_path: .*checkpoint"):
        _check_evaluation_outputs(cfg, checkpoint, tmp_path / "evaluation")
    _check_evaluation_outputs(_export_cfg(usd=True), checkpoint, tmp_path / "evaluation")
    assert checkpoint.read_bytes() == b"weights"


# --- the run-directory lock ---------------------------------------------------------------------------------

HOLDER = textwrap.dedent("""
    import sys, time
    from shapeverse_warp.outputs import RunLock
    from shapeverse_warp.signals import graceful_stop
    with graceful_stop():
        try:
            with RunLock(sys.argv[1]):
                print("locked", flush=True)
                sys.stdin.readline()
        except KeyboardInterrupt:
            sys.exit(143)
""")


@pytest.fixture()
def holder(tmp_path):
    """A second process that holds tmp_path/run's lock until its stdin closes."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(run_dir)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, cwd=REPO)
    assert proc.stdout.readline().strip() == "locked"
    yield proc, run_dir
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def test_second_lock_is_refused_naming_directory_and_pid(holder):
    proc, run_dir = holder
    with pytest.raises(RunLockedError) as caught:
        with RunLock(run_dir):
            pass
    message = str(caught.value)
    assert f"pid {proc.pid}" in message and str(run_dir) in message and "\n" not in message
    assert read_lock(run_dir / LOCK_NAME)["pid"] == proc.pid  # the holder's lock is left alone
    proc.stdin.close()
    assert proc.wait(timeout=30) == 0
    assert not (run_dir / LOCK_NAME).exists()
    with RunLock(run_dir):  # free again
        assert read_lock(run_dir / LOCK_NAME)["pid"] == os.getpid()


def test_training_and_evaluation_refuse_a_locked_run_dir(holder):
    from shapeverse_warp.evaluation import run_evaluation
    from shapeverse_warp.training import run_training

    proc, run_dir = holder
    (run_dir / "checkpoints").mkdir()
    from shapeverse_warp.settings import RunSettings, TrainConfig

    cfg = RunSettings(train=TrainConfig(max_iterations=1))
    with pytest.raises(RunLockedError, match=f"pid {proc.pid}"):
        run_training(cfg, run_dir)
    with pytest.raises(RunLockedError, match=f"pid {proc.pid}"):
        run_evaluation(cfg, run_dir / "checkpoints", run_dir / "evaluation")
    assert not (run_dir / "evaluation").exists()


def test_sigterm_releases_the_lock(holder):
    proc, run_dir = holder
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 143
    assert not (run_dir / LOCK_NAME).exists()


def test_stale_lock_of_a_dead_process_is_replaced(tmp_path):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    import socket

    lock = tmp_path / LOCK_NAME
    lock.write_text(f'{{"pid": {gone.pid}, "host": "{socket.gethostname()}"}}\n')
    with RunLock(tmp_path):
        assert read_lock(lock)["pid"] == os.getpid()
    assert not lock.exists()
    lock.write_text(f"{gone.pid} {socket.gethostname()}\n")  # the plain "pid host" form
    with RunLock(tmp_path):
        assert read_lock(lock)["pid"] == os.getpid()


def test_lock_is_released_after_an_exception_and_nests_in_one_process(tmp_path):
    run_dir = tmp_path / "run"
    with pytest.raises(ZeroDivisionError):
        with RunLock(run_dir):
            assert (run_dir / LOCK_NAME).is_file()
            raise ZeroDivisionError("inside the run")
    assert not (run_dir / LOCK_NAME).exists()
    assert not run_dir.exists()  # created by the lock, left empty: removed again
    run_dir.mkdir()
    with RunLock(run_dir):
        with RunLock(run_dir):  # a training run's closing evaluation
            pass
        assert (run_dir / LOCK_NAME).is_file()  # still held by the outer one
        other = subprocess.run([sys.executable, "-c", "import sys; from shapeverse_warp.outputs import RunLock\n"
                                "RunLock(sys.argv[1]).acquire()", str(run_dir)], cwd=REPO, capture_output=True,
                               text=True, timeout=60)
        assert other.returncode != 0 and f"pid {os.getpid()}" in other.stderr
    assert not (run_dir / LOCK_NAME).exists()
