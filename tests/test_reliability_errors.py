"""Bad input, round 3: every exception class that reaches the user gets one ``error:`` line and exit 2.

Classes (docs/RELIABILITY.md, "Round 3"): numbers too large to compute with (OverflowError), input nested
beyond Python's recursion limit (RecursionError), MemoryError, OSError naming its path, an unknown Warp
device, a run directory behind a symbolic link loop; input that was silently accepted (empty ``--betas``
fields, ``usd preview --frames 0``); valid input that was refused (a motion read from a pipe, a non-ASCII
run directory).

Every case runs the real entry point as a subprocess (``python -m shapeverse_warp ...``, ``train.py``) with
the repository root as working directory and asserts: exit 2, exactly one line on stderr (Warp's "no CUDA
driver" notice on a machine without a GPU aside), no traceback, and the named field or path in it. The
MemoryError / generic-class cases call ``entry.guarded`` / ``cli.main`` in a subprocess, since no command
line reaches those classes by itself any more once the specific fixes are in.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from test_bad_inputs import bvh_text, deepmimic_doc

REPO = Path(__file__).resolve().parents[1]
TIMEOUT_S = 240
TRAIN_ARGS = ["train.device=cpu", "train.num_envs=2", "train.max_iterations=1", "train.evaluate_at_end=false",
              "train.progress_bar=false"]


# ------------------------------------------------------------------------------------------------ helpers
def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR", "SHAPEVERSE_DEBUG")}
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def cli(*argv, env=None, preexec_fn=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shapeverse_warp", *map(str, argv)], cwd=REPO, env=env or _env(),
                          capture_output=True, text=True, timeout=TIMEOUT_S, preexec_fn=preexec_fn)


def train(*overrides, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "train.py"), *map(str, overrides)], cwd=REPO,
                          env=env or _env(), capture_output=True, text=True, timeout=TIMEOUT_S)


def python(code: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env or _env(), capture_output=True,
                          text=True, timeout=TIMEOUT_S)


def _stderr_lines(result) -> list[str]:
    # Warp prints a notice when it finds no CUDA driver (a CPU-only machine); it is not ours.
    return [line for line in result.stderr.splitlines()
            if line.strip() and not line.startswith("Warp CUDA warning")]


def one_error(result, *expect: str) -> str:
    """Assert exit 2, exactly one stderr line ``error: ...`` holding every ``expect``, no traceback."""
    lines = _stderr_lines(result)
    assert result.returncode == 2, f"exit {result.returncode}\nstdout: {result.stdout}\nstderr: {result.stderr}"
    assert "Traceback" not in result.stderr, result.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for text in expect:
        assert text in lines[0], f"{text!r} not in: {lines[0]}"
    return lines[0]


def _no_file_limit_signal():
    """preexec: files may grow to 200 bytes; beyond, write() fails with EFBIG (an OSError without a
    filename, like ENOSPC on a full disk) instead of SIGXFSZ killing the process."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (200, resource.RLIM_INFINITY))


def deep_json(path: Path, depth: int = 100_000, kind: str = "array") -> Path:
    inner = "[" * depth + "]" * depth if kind == "array" else '{"a":' * depth + "1" + "}" * depth
    path.write_text('{"Loop": "wrap", "Frames": ' + inner + "}")
    return path


# ------------------------------------------------------------------------- OverflowError: height / mass
@pytest.mark.parametrize("argv,expect", [
    (["body", "--height", "1e308", "--mass", "70"], ["height", "1e+308", "out of range", "10 m"]),
    (["body", "--height", "1.7", "--mass", "1e308"], ["mass", "1e+308", "out of range", "10000 kg"]),
    (["motion", "retarget", "--motion", "walk", "--height", "1e308", "--mass", "70"], ["height", "1e+308"]),
])
def test_overflow_height_mass(argv, expect, tmp_path):
    out = tmp_path / "out.json"
    result = cli(*argv, "--json", out)
    line = one_error(result, *expect)
    assert len(line) < 300, line  # was a 600-digit mass
    assert not out.exists()


def test_overflow_height_in_a_population(tmp_path):
    result = train("body.bodies=[{height:1e308,mass:70}]", f"hydra.run.dir={tmp_path / 'run'}", *TRAIN_ARGS)
    one_error(result, "height", "1e+308", "out of range")
    assert not (tmp_path / "run").exists()


def test_overflow_generic_line():
    """Any other OverflowError reaching an entry point: one line, exit 2."""
    result = python("from shapeverse_warp.entry import guarded; guarded(lambda: int(float('inf')))")
    one_error(result, "too large to compute with", "OverflowError", "infinity")


# ----------------------------------------------------------------- RecursionError: deeply nested JSON
@pytest.mark.parametrize("kind", ["array", "object"])
def test_recursion_motion_info(kind, tmp_path):
    path = deep_json(tmp_path / f"deep_{kind}.json", kind=kind)
    out = tmp_path / "info.json"
    one_error(cli("motion", "info", path, "--json", out), f"deep_{kind}.json", "nested too deeply")
    assert not out.exists()


def test_recursion_through_training(tmp_path):
    path = deep_json(tmp_path / "deep.json")
    run_dir = tmp_path / "run"
    one_error(train(f"motion.clip={path}", f"hydra.run.dir={run_dir}", *TRAIN_ARGS), "deep.json",
              "nested too deeply")
    assert not run_dir.exists()  # refused before hydra creates the run directory


def test_recursion_generic_line():
    code = ("from shapeverse_warp.entry import guarded\n"
            "def down(n): return down(n + 1)\n"
            "guarded(down, 0)")
    one_error(python(code), "nested too deeply", "RecursionError", "maximum recursion depth")


# ------------------------------------------------------------------------------------------ MemoryError
def test_memory_error_entry():
    one_error(python("from shapeverse_warp.entry import guarded; guarded(lambda: bytearray(1 << 62))"),
              "out of memory", "MemoryError")


def test_memory_error_cli_names_the_allocation():
    """numpy's allocation error says how much was asked for; the CLI prints it on one line."""
    code = ("import sys, numpy as np\n"
            "import shapeverse_warp.motion.loaders as m\n"
            "m.load_motion = lambda *a, **k: np.empty((1 << 30, 1 << 20))\n"
            "from shapeverse_warp.cli import main\n"
            "sys.exit(main(['motion', 'info', 'walk']))")
    one_error(python(code), "out of memory", "Unable to allocate")


def test_memory_error_traceback_with_full_error():
    result = python("from shapeverse_warp.entry import guarded; guarded(lambda: bytearray(1 << 62))",
                    env=_env(HYDRA_FULL_ERROR="1"))
    assert result.returncode != 0 and "Traceback" in result.stderr and "MemoryError" in result.stderr


# ------------------------------------------------------------------------------- OSError names the path
@pytest.mark.parametrize("argv,name", [
    (["body", "--preset", "base"], "body.json"),
    (["motion", "info", "walk"], "info.json"),
    (["motion", "retarget", "--motion", "walk"], "walk.json"),
])
def test_oserror_without_filename_names_the_output(argv, name, tmp_path):
    """write() failing with no filename (EFBIG here, ENOSPC on a full disk) used to print
    ``error: : File too large``; now the output is named, and nothing is left behind."""
    out = tmp_path / "out" / name
    result = cli(*argv, "--json", out, preexec_fn=_no_file_limit_signal)
    line = one_error(result, str(out), "File too large")
    assert not line.startswith("error: :"), line
    assert not out.exists() and not list(out.parent.iterdir())


def test_oserror_line_maps_atomic_temporary_and_rename(tmp_path):
    from shapeverse_warp.entry import error_line

    target = tmp_path / "walk.json"

    def fill_disk():
        with open(tmp_path / ".walk.ab12cd_9.tmp.json", "w") as handle:  # noqa: F841 (the frame holds it)
            raise OSError(28, "No space left on device")

    try:
        fill_disk()
    except OSError as exc:
        assert error_line(exc) == f"{target}: No space left on device"
    rename = OSError(18, "Invalid cross-device link", "/a/x.tmp", None, "/b/x")
    assert error_line(rename) == "/a/x.tmp -> /b/x: Invalid cross-device link"
    assert error_line(ValueError("a bug")) is None  # not ours: the traceback shows


def test_oserror_debug_shows_traceback(tmp_path):
    result = cli("--debug", "body", "--preset", "base", "--json", tmp_path / "body.json",
                 preexec_fn=_no_file_limit_signal)
    assert result.returncode != 0 and "Traceback" in result.stderr and "File too large" in result.stderr


# ------------------------------------------------------------------------------- unknown Warp device
@pytest.mark.parametrize("device,expect", [
    ("bogus:7", ["--device", "'bogus:7'", "not a Warp device"]),
    ("gpu", ["--device", "'gpu'", "cpu, cuda or cuda:N"]),
    ("cuda:99", ["--device", "'cuda:99'", "Warp sees"]),
])
def test_retarget_unknown_device(device, expect, tmp_path):
    out = tmp_path / "walk.json"
    one_error(cli("motion", "retarget", "--motion", "walk", "--device", device, "--json", out), *expect)
    assert not out.exists()


# ---------------------------------------------------------------------- run directory: symlink loops
def _loop_dirs(tmp: Path) -> dict:
    (tmp / "self").symlink_to("self")
    (tmp / "a").symlink_to("b")
    (tmp / "b").symlink_to("a")
    (tmp / "dangling").symlink_to(tmp / "nowhere")
    return {"self": (tmp / "self", tmp / "self"), "self_child": (tmp / "self" / "run", tmp / "self"),
            "mutual": (tmp / "a" / "run", tmp / "a"), "dangling": (tmp / "dangling", tmp / "dangling")}


@pytest.mark.parametrize("which", ["self", "self_child", "mutual", "dangling"])
def test_run_dir_symlink_loop(which, tmp_path):
    run_dir, culprit = _loop_dirs(tmp_path)[which]
    result = train(f"hydra.run.dir={run_dir}", *TRAIN_ARGS)
    expect = "which does not exist" if which == "dangling" else "symbolic link loop"
    one_error(result, "hydra.run.dir", f"{culprit} is a", expect)
    assert not (tmp_path / "nowhere").exists()


def test_run_dir_symlink_loop_full_error(tmp_path):
    run_dir, _ = _loop_dirs(tmp_path)["self"]
    result = train(f"hydra.run.dir={run_dir}", *TRAIN_ARGS, env=_env(HYDRA_FULL_ERROR="1"))
    assert result.returncode != 0 and "Traceback" in result.stderr and "symbolic link loop" in result.stderr


# -------------------------------------------------------------------------- --betas with empty fields
@pytest.mark.parametrize("betas,expect", [
    ("0.5,1.0,,,", ["betas[2], betas[3], betas[4]", "empty fields", "'0.5,1.0,,,'"]),
    ("0.5,,1.0", ["betas[1]", "empty field", "'0.5,,1.0'"]),
    ("0.5,1.0,", ["betas[2]", "empty field"]),
    (",", ["betas[0], betas[1]", "empty fields"]),
])
def test_betas_empty_fields(betas, expect, tmp_path):
    out = tmp_path / "body.json"
    one_error(cli("body", f"--betas={betas}", "--json", out), *expect)
    assert not out.exists()


def test_betas_empty_field_in_retarget(tmp_path):
    one_error(cli("motion", "retarget", "--motion", "walk", "--betas", "0.5,1.0,,,"), "betas[2]", "empty field")


def test_betas_with_spaces_still_accepted(tmp_path):
    out = tmp_path / "body.json"
    result = cli("body", "--betas", "0.5, 1.0", "--json", out)
    assert result.returncode == 0, result.stderr
    assert json.loads(out.read_text())["betas"][:2] == [0.5, 1.0]


# ------------------------------------------------------------------------------- usd preview --frames
@pytest.fixture(scope="module")
def stage(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("stage") / "walk.usda"
    result = cli("motion", "retarget", "--motion", "walk", "--usd", path)
    assert result.returncode == 0, result.stderr
    return path


@pytest.mark.parametrize("frames", ["0", "-3"])
def test_preview_frames_below_one(frames, stage, tmp_path):
    png = tmp_path / "p.png"
    one_error(cli("usd", "preview", stage, "--png", png, f"--frames={frames}"), "--frames", frames, ">= 1")
    assert not png.exists()


def test_preview_one_frame_accepted(stage, tmp_path):
    png = tmp_path / "p.png"
    result = cli("usd", "preview", stage, "--png", png, "--frames", "1")
    assert result.returncode == 0, result.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------------------- a motion from a pipe
def test_motion_info_from_process_substitution(tmp_path):
    """``motion info <(cat walk.bvh)``: detection used to consume the pipe's first bytes."""
    bvh = tmp_path / "walk.bvh"
    bvh.write_text(bvh_text())
    out = tmp_path / "info.json"
    command = f'"{sys.executable}" -m shapeverse_warp motion info <(cat "{bvh}") --json "{out}"'
    result = subprocess.run(["bash", "-c", command], cwd=REPO, env=_env(), capture_output=True, text=True,
                            timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stderr
    doc = json.loads(out.read_text())
    assert doc["frames"] == 3, doc


def _fifo_writer(fifo: Path, data: bytes) -> threading.Thread:
    def write():
        with open(fifo, "wb") as handle:  # blocks until the command opens the FIFO
            handle.write(data)

    thread = threading.Thread(target=write, daemon=True)
    thread.start()
    return thread


def test_motion_info_from_fifo(tmp_path):
    fifo = tmp_path / "walk_fifo"
    os.mkfifo(fifo)
    thread = _fifo_writer(fifo, json.dumps(deepmimic_doc()).encode())
    result = cli("motion", "info", fifo)
    thread.join(timeout=10)
    assert result.returncode == 0, result.stderr
    assert "3 frames" in result.stdout or "frames" in result.stdout, result.stdout


def test_motion_from_fifo_bad_content_names_the_fifo(tmp_path):
    fifo = tmp_path / "bad_fifo"
    os.mkfifo(fifo)
    thread = _fifo_writer(fifo, b"not a motion\n")
    result = cli("motion", "info", fifo)
    thread.join(timeout=10)
    line = one_error(result, str(fifo), "unknown motion format")
    assert "shapeverse_stream_" not in line, line  # the temporary copy is not what the user gave


# ----------------------------------------------------------------------- non-ASCII run directory
def test_non_ascii_run_dir_unquoted_says_how_to_quote(tmp_path):
    run_dir = tmp_path / "läuf"
    line = one_error(train(f"hydra.run.dir={run_dir}", *TRAIN_ARGS), "non-ASCII", f"hydra.run.dir='{run_dir}'")
    assert "in a shell" in line
    assert not run_dir.exists()


@pytest.mark.parametrize("quote", ["'", '"'])
def test_non_ascii_run_dir_quoted_is_accepted(quote, tmp_path):
    """Quoted, hydra 1.3 parses the value: the command goes on to validation (and fails there on purpose,
    so nothing runs)."""
    run_dir = tmp_path / "läuf"
    result = train(f"hydra.run.dir={quote}{run_dir}{quote}", *TRAIN_ARGS, "train.max_iterations=0")
    one_error(result, "train.max_iterations", "got 0")


def test_non_ascii_run_dir_quoted_still_checked(tmp_path):
    """The quotes are stripped before the run-directory check: a quoted path under a file is refused."""
    blocker = tmp_path / "blöcker"
    blocker.write_text("a file\n")
    one_error(train(f"hydra.run.dir='{blocker / 'run'}'", *TRAIN_ARGS), "hydra.run.dir", "blöcker",
              "not a directory")


def test_corpus_size():
    """≥ 15 subprocess cases (docs/RELIABILITY.md reports on them)."""
    import inspect

    tests = [f for name, f in globals().items() if name.startswith("test_") and callable(f)]
    assert len(tests) >= 15 and all(inspect.isfunction(f) for f in tests)


def test_oserror_behind_a_checkpoint_writers_runtime_error(tmp_path):
    """torch's checkpoint writer answers a failed write (here EFBIG from a file-size limit, as ENOSPC on a
    full disk) with its own RuntimeError raised while handling the OSError: the user gets the OSError's line
    naming the checkpoint, exit 2, and the checkpoint already there is untouched."""
    target = tmp_path / "ck.pt"
    target.write_bytes(b"the earlier checkpoint")
    code = (
        "import resource, signal, torch\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (100000, 100000))\n"
        "from shapeverse_warp.entry import guarded\n"
        "from shapeverse_warp.atomic import atomic_write\n"
        f"guarded(atomic_write, {str(target)!r}, lambda f: torch.save({{'w': torch.zeros(100000)}}, f))\n")
    one_error(python(code), "ck.pt", "File too large")
    assert target.read_bytes() == b"the earlier checkpoint"
    assert [p.name for p in tmp_path.iterdir()] == ["ck.pt"]  # no temporary left behind
