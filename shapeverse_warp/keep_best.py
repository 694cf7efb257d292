"""Keep-best for a run that starts from a trained policy: the run's result tracks each of its bodies at least
as well as the policy it started from.

A fine-tune on a few envs (the CPU main job: 16 envs, 384 samples per iteration) follows noisy gradients;
even KL-bounded, 150 iterations can drift away from the clip (measured on ``large_bmi``: MPJPE over 9 start
phases 43.3 / 50.9 / 44.6 mm → 46.8 / 58.1 / 53.1 mm). So the run validates what it has:

1. *screen*: the start policy and every checkpoint when it is saved are rolled out deterministically (mean
   action) on the run's listed bodies (``body.bodies``, no random ones) from ``train.keep_best_start_phases``
   phases (clip time 0 and seeded ones) for ``train.keep_best_seconds``. A checkpoint is a candidate when
   every body succeeds as often and has an MPJPE no higher than the start policy's; the candidate with the
   lowest mean MPJPE is kept (copied to ``checkpoints/keep_best_candidate.pt``, since old checkpoints are
   pruned).
2. *confirm*: at the end the start policy and the kept candidate are rolled out exactly as the closing
   evaluation rolls them out (``export.start_phases``, ``export.phase_seed``, ``export.seconds``); the
   candidate becomes the run's result only when, there too, no body succeeds less often or tracks worse.
   Otherwise the result is the start policy.

The result is ``checkpoints/best.pt`` (a copy of the chosen file; ``latest`` still names the newest
checkpoint, which ``train.resume`` continues); ``checkpoints/keep_best.json`` holds every screen and the
before → after table of the confirm, which the log and the report give per body.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import time
from pathlib import Path

import numpy as np

from shapeverse_warp.atomic import atomic_write_text
from shapeverse_warp.settings import RunSettings

log = logging.getLogger("shapeverse_warp")

BEST_NAME = "best.pt"
CANDIDATE_NAME = "keep_best_candidate.pt"
STATE_NAME = "keep_best.json"
REPORT_HEADING = "## Fine-tune: before → after (keep-best)"


def no_worse(table: dict, start: dict, tolerance_mm: float = 0.0) -> bool:
    """Every body of ``start`` succeeds in ``table`` at least as often and with an MPJPE no higher (plus
    ``tolerance_mm``)."""
    for name, before in start.items():
        after = table.get(name)
        if after is None or after["success_rate"] < before["success_rate"] - 1e-9:
            return False
        if before["mpjpe_mm"] is not None and (after["mpjpe_mm"] is None
                                               or after["mpjpe_mm"] > before["mpjpe_mm"] + tolerance_mm):
            return False
    return True


def mean_mpjpe(table: dict) -> float:
    values = [row["mpjpe_mm"] for row in table.values() if row["mpjpe_mm"] is not None]
    return float(np.mean(values)) if values else float("inf")


def _brief(table: dict) -> dict:
    return {name: {"success_rate": row["success_rate"], "mpjpe_mm": row["mpjpe_mm"],
                   "mpjpe_clip_time_0_mm": row.get("mpjpe_clip_time_0_mm")} for name, row in table.items()}


def _mm(value) -> str:
    return "–" if value is None else f"{value:.1f}"


def before_after_lines(before: dict, after: dict) -> list[str]:
    """One line per body: MPJPE (mean over the start phases) and success, before → after."""
    return [f"{name}: MPJPE {_mm(row['mpjpe_mm'])} → {_mm(after[name]['mpjpe_mm'])} mm, success "
            f"{row['success_rate']:.2f} → {after[name]['success_rate']:.2f}" for name, row in before.items()]


class Validator:
    """Deterministic rollouts of checkpoints on a fixed set of bodies and start phases (one env, reused)."""

    def __init__(self, cfg: RunSettings, device: str, specs: list, phases: np.ndarray, seconds: float,
                 label: str):
        from shapeverse_warp.env.factory import build_env
        from shapeverse_warp.progress import heartbeat

        self.specs, self.phases, self.label = specs, phases, label
        with heartbeat(f"keep-best: building the {label} envs"):
            self.env = build_env(cfg, device, body_specs=specs, num_envs=len(specs) * len(phases),
                                 random_start=False, max_episode_length=10**9, use_graph=True)
        self.env.set_start_phases(np.repeat(phases, len(specs)))
        theta = self.env.theta_np.copy() if cfg.export.theta is None else float(cfg.export.theta)
        self.env.set_theta(theta)
        self.frames = max(2, int(round(float(seconds) / self.env.frame_dt)))
        self.device = device

    def table(self, checkpoint: Path, progress: str | None = None) -> dict:
        with _rng_untouched(self.device):
            return self._table(checkpoint, progress)

    def _table(self, checkpoint: Path, progress: str | None) -> dict:
        from shapeverse_warp.evaluation import phase_table, rollout_policy
        from shapeverse_warp.rl.checkpoints import load_policy

        policy, _, meta = load_policy(checkpoint, device="cuda:0" if self.device.startswith("cuda") else "cpu")
        if meta["num_obs"] != self.env.num_obs or meta["num_actions"] != self.env.num_actions:
            return {}
        rollout = rollout_policy(self.env, policy, self.frames, progress=progress)
        return phase_table(rollout, len(self.specs), self.phases, self.env.clip_duration)


@contextlib.contextmanager
def _rng_untouched(device: str):
    """The global generators (torch, CUDA, NumPy, Python) as they were before the block: a screen between two
    iterations (its network is initialised before the checkpoint's weights are loaded) leaves training's random
    stream, and so a resumed run's, exactly as without keep-best."""
    import random

    import torch

    numpy_state, python_state = np.random.get_state(), random.getstate()
    devices = [torch.device(device).index or 0] if device.startswith("cuda") else []
    with torch.random.fork_rng(devices=devices):
        try:
            yield
        finally:
            np.random.set_state(numpy_state)
            random.setstate(python_state)


def validation_specs(cfg: RunSettings) -> list:
    """The run's listed bodies (``body.bodies``, duplicates removed): the bodies the closing evaluation rolls
    out (without ``export.random_bodies``)."""
    from shapeverse_warp.evaluation import _unique_specs

    return _unique_specs(list(cfg.body.bodies))


class KeepBest:
    """Screens the start policy and each saved checkpoint; :meth:`finish` confirms and writes the result."""

    def __init__(self, cfg: RunSettings, device: str, start: Path, checkpoint_dir: Path):
        from shapeverse_warp.evaluation import start_phases

        self.cfg, self.device = cfg, device
        self.start = Path(start)
        self.checkpoint_dir = Path(checkpoint_dir)
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        self.specs = validation_specs(cfg)
        phases = start_phases(int(cfg.train.keep_best_start_phases), int(cfg.export.phase_seed))
        t0 = time.time()
        self.screen = Validator(cfg, device, self.specs, phases, float(cfg.train.keep_best_seconds), "screen")
        log.info("keep-best: validating the start policy and each saved checkpoint on %d bodies × %d start "
                 "phases × %.1f s (built in %.1f s); the run's result is the best of them, never worse than the "
                 "start on any body (train.keep_best=false: the last checkpoint)", len(self.specs), len(phases),
                 self.screen.frames * self.screen.env.frame_dt, time.time() - t0)
        self.state = self._load_state()
        if "start" not in self.state["screens"]:
            self.state["start_path"] = str(self.start)
            self.state["screens"]["start"] = _brief(self._screen(self.start, "start"))
            self.state["best"] = "start"
            self._save_state()

    # ------------------------------------------------------------------------------------ state
    def _load_state(self) -> dict:
        path = self.checkpoint_dir / STATE_NAME
        try:
            state = json.loads(path.read_text())
            if state.get("start_path") == str(self.start) and isinstance(state.get("screens"), dict):
                return state
        except (OSError, ValueError):
            pass
        return {"start_path": str(self.start), "screens": {}, "best": "start"}

    def _save_state(self) -> None:
        atomic_write_text(self.checkpoint_dir / STATE_NAME, json.dumps(self.state, indent=2) + "\n")

    def _screen(self, path: Path, name: str) -> dict:
        t0 = time.time()
        table = self.screen.table(path)
        log.info("keep-best screen %s: %s (%.1f s)", name, ", ".join(
            f"{body} {_mm(row['mpjpe_mm'])} mm / {row['success_rate']:.2f}" for body, row in table.items()),
            time.time() - t0)
        return table

    # --------------------------------------------------------------------------------- screening
    def consider(self, iteration: int, path: Path) -> None:
        """Screen the checkpoint just saved at ``path``; keep it as the candidate when it is the best so far."""
        name = f"model_{int(iteration)}.pt"
        if name in self.state["screens"]:
            return
        table = _brief(self._screen(Path(path), name))
        self.state["screens"][name] = table
        start = self.state["screens"]["start"]
        best = self.state["screens"][self.state["best"]]
        if table and no_worse(table, start) and mean_mpjpe(table) < mean_mpjpe(best):
            tmp = self.checkpoint_dir / f".{CANDIDATE_NAME}.tmp"
            shutil.copyfile(path, tmp)
            os.replace(tmp, self.checkpoint_dir / CANDIDATE_NAME)
            self.state["best"] = name
            log.info("keep-best: %s is the best so far (mean MPJPE %.1f mm against the start's %.1f)", name,
                     mean_mpjpe(table), mean_mpjpe(start))
        self._save_state()

    # ------------------------------------------------------------------------------------ result
    def finish(self) -> Path:
        """Confirm the candidate over the evaluation's start phases; write ``best.pt`` and the table."""
        from shapeverse_warp.evaluation import start_phases

        cfg = self.cfg
        phases = start_phases(int(cfg.export.start_phases), int(cfg.export.phase_seed))

        def confirm(path: Path, name: str) -> dict:
            # A fresh env for each policy, built as the closing evaluation builds its own: the same numbers as
            # that evaluation to the last digit (a second rollout in a reused env differs by ~0.1 mm).
            full = Validator(cfg, self.device, self.specs, phases, float(cfg.export.seconds), "confirm")
            return _brief(full.table(path, progress=f"keep-best: {name} ({full.env.num_envs} envs)")), full

        log.info("keep-best: the start policy over the evaluation's %d bodies × %d start phases", len(self.specs),
                 len(phases))
        before, full = confirm(self.start, "start")
        what = f"{len(self.specs)} bodies × {len(phases)} start phases × {full.frames * full.env.frame_dt:.1f} s"
        candidate = self.state["best"]
        after, chosen, source = before, "start", self.start
        if candidate != "start":
            log.info("keep-best: %s (the best screened) over the same %s", candidate, what)
            table, _ = confirm(self.checkpoint_dir / CANDIDATE_NAME, candidate)
            if table and no_worse(table, before):
                after, chosen, source = table, candidate, self.checkpoint_dir / CANDIDATE_NAME
            else:
                log.info("keep-best: %s tracks some body worse than the start over all start phases; keeping the "
                         "start policy", candidate)
        else:
            log.info("keep-best: no checkpoint screened at least as well as the start on every body; the result "
                     "is the start policy")
        tmp = self.checkpoint_dir / f".{BEST_NAME}.tmp"
        shutil.copyfile(source, tmp)
        os.replace(tmp, self.checkpoint_dir / BEST_NAME)
        self.state.update({"chosen": chosen, "confirm": {"start_phases": [float(p) for p in phases],
                                                          "seconds": float(full.frames * full.env.frame_dt),
                                                          "before": before, "after": after}})
        self._save_state()
        log.info("keep-best: the run's result is %s (%s) → checkpoints/%s; over %s:", chosen,
                 self.start if chosen == "start" else f"iteration {chosen[6:-3]}", BEST_NAME, what)
        for line in before_after_lines(before, after):
            log.info("keep-best:   %s", line)
        return self.checkpoint_dir / BEST_NAME


def report_section(state: dict) -> str:
    """The report's section: the result chosen and, per body, before → after."""
    confirm = state.get("confirm") or {}
    before, after = confirm.get("before") or {}, confirm.get("after") or {}
    chosen = state.get("chosen", "start")
    lines = [REPORT_HEADING, "",
             f"The run started from `{state.get('start_path')}` and its result (`checkpoints/{BEST_NAME}`, evaluated "
             f"above) is **{'the start policy' if chosen == 'start' else chosen}**: the checkpoint that screened "
             "best, kept only when no body tracks worse or succeeds less often than with the start policy over "
             f"the evaluation's {len(confirm.get('start_phases', []))} start phases × "
             f"{confirm.get('seconds', 0):.1f} s "
             "(mean action; MPJPE = mean over the start phases).", "",
             "| body | MPJPE before [mm] | MPJPE after [mm] | success before | success after |",
             "|---|---|---|---|---|"]
    for name, row in before.items():
        lines.append(f"| {name} | {_mm(row['mpjpe_mm'])} | {_mm(after[name]['mpjpe_mm'])} | "
                     f"{row['success_rate']:.2f} | {after[name]['success_rate']:.2f} |")
    screens = state.get("screens") or {}
    if screens:
        lines += ["", "Screen (each checkpoint when saved; mean MPJPE over the bodies, fewer phases): " + ", ".join(
            f"{name} {mean_mpjpe(table):.1f} mm" for name, table in screens.items() if table) + "."]
    return "\n".join(lines) + "\n"
