"""What a training run logs: ``metrics.csv``, TensorBoard events and the progress bar's numbers, and the
episode statistics behind them.

Files in the run directory (rank 0 only):
    metrics.csv                        one row per iteration, one column per logged scalar
    events.out.tfevents.*              the same scalars for TensorBoard

:class:`EpisodeStats` follows every env's running episode (return, length, the env's per-term sums) on the
device during a rollout and keeps the last 100 finished episodes of each on the host, read once per rollout.
"""

from __future__ import annotations

import csv
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch

from shapeverse_warp.atomic import atomic_write

RECENT_EPISODES = 100
"""Finished episodes over which ``episode/*_mean`` is taken."""


def progress_postfix(row: dict) -> dict:
    """The training bar's numbers from a metrics row: ``reward`` = the mean return of recently finished
    episodes, or, before any episode has ended, ``step_reward`` = the mean reward per env step of this
    iteration's rollout (``reward/step_mean``); ``sps`` = samples/s."""
    out = {}
    if row.get("episode/return_mean", "") != "":
        out["reward"] = f"{row['episode/return_mean']:.3g}"
    elif row.get("reward/step_mean", "") != "":
        out["step_reward"] = f"{row['reward/step_mean']:.3g}"
    else:
        out["reward"] = "-"
    out["sps"] = f"{row['perf/samples_per_s']:.0f}"
    return out


class MetricsCSV:
    """``metrics.csv``: one row per iteration, one column per scalar.

    The header is taken from the first row. A key that appears later extends the header: the file is
    rewritten (atomically) with the new column, earlier rows leaving it empty. Keys missing from a row are
    left empty. On resume, rows beyond the resumed iteration (logged after the checkpoint) are dropped.
    """

    def __init__(self, path: Path, resume_iteration: int | None = None):
        self.path = path
        self.columns: list[str] = []
        if path.is_file():
            with open(path, newline="") as file:
                reader = csv.DictReader(file)
                self.columns = list(reader.fieldnames or [])
                rows = list(reader)
            if resume_iteration is not None:
                kept = [row for row in rows if row.get("iteration", "") != ""
                        and int(float(row["iteration"])) <= resume_iteration]
                if len(kept) != len(rows):
                    self._rewrite(kept)

    def _rewrite(self, rows: list[dict]) -> None:
        def write(file):
            text = _TextWriter(file)
            writer = csv.DictWriter(text, fieldnames=self.columns, restval="", extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
        atomic_write(self.path, write, durable=True)

    def append(self, row: dict[str, Any]) -> None:
        new_columns = [key for key in row if key not in self.columns]
        if new_columns:
            rows = []
            if self.path.is_file():
                with open(self.path, newline="") as file:
                    rows = list(csv.DictReader(file))
            self.columns += new_columns
            self._rewrite(rows)
        with open(self.path, "a", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=self.columns, restval="", extrasaction="ignore")
            writer.writerow({key: _format(value) for key, value in row.items()})


class _TextWriter:
    """Lets csv write text into a binary file object."""

    def __init__(self, binary):
        self.binary = binary

    def write(self, text: str) -> int:
        return self.binary.write(text.encode())


def _format(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def scalar_mean(value) -> torch.Tensor | float:
    if isinstance(value, torch.Tensor):
        return value.detach().float().mean()
    return float(value)


class EpisodeStats:
    """Running episode sums of every env and the recent finished episodes.

    Per step (:meth:`add_step`, no host sync): the reward and the env's ``extras["episode_terms"]`` are added
    to each env's running sums, recorded for step ``t`` of the rollout, and reset where the episode ended.
    After the rollout (:meth:`end_rollout`, one read-back): the sums of the episodes that ended are appended to
    the recent ones. Selecting them with ``dones`` inside the loop would sync the device once per term and step.

    Args:
        num_steps: rollout length T.
        num_envs: N.
        device: torch device of the sums.
    """

    def __init__(self, num_steps: int, num_envs: int, device: torch.device):
        self.num_steps, self.num_envs, self.device = num_steps, num_envs, device
        self.episode_return = torch.zeros(num_envs, device=device)
        self.episode_length = torch.zeros(num_envs, device=device)
        self.term_sums: dict[str, torch.Tensor] = {}
        self.recent_returns: deque[float] = deque(maxlen=RECENT_EPISODES)
        self.recent_lengths: deque[float] = deque(maxlen=RECENT_EPISODES)
        self.recent_term_returns: dict[str, deque[float]] = {}
        self._finished_returns = torch.zeros(num_steps, num_envs, device=device)
        self._finished_lengths = torch.zeros_like(self._finished_returns)
        self._finished_mask = torch.zeros(num_steps, num_envs, dtype=torch.bool, device=device)
        self._finished_terms: dict[str, torch.Tensor] = {}
        self._rollout_terms: set[str] = set()  # the terms the env reported in this rollout

    def begin_rollout(self) -> None:
        self._finished_mask.zero_()
        self._rollout_terms.clear()

    def add_step(self, t: int, rewards: torch.Tensor, dones: torch.Tensor, terms: dict[str, torch.Tensor]) -> None:
        """Step ``t``: ``rewards`` (N,) float32, ``dones`` (N,) bool, ``terms`` name -> (N,) on any device."""
        self.episode_return += rewards
        self.episode_length += 1
        self._finished_returns[t] = self.episode_return
        self._finished_lengths[t] = self.episode_length
        self._finished_mask[t] = dones
        self.episode_return.masked_fill_(dones, 0.0)
        self.episode_length.masked_fill_(dones, 0.0)
        for key, value in terms.items():
            sums = self.term_sums.get(key)
            if sums is None:
                sums = self.term_sums[key] = torch.zeros(self.num_envs, device=self.device)
            sums += value.to(self.device, torch.float32).reshape(-1)
            finished = self._finished_terms.get(key)
            if finished is None:
                finished = self._finished_terms[key] = torch.zeros_like(self._finished_returns)
            if key not in self._rollout_terms:
                self._rollout_terms.add(key)
                finished.zero_()
            finished[t] = sums
            sums.masked_fill_(dones, 0.0)

    def end_rollout(self) -> None:
        """Appends the episodes that ended in this rollout to the recent ones (one host read-back)."""
        mask = self._finished_mask
        self.recent_returns.extend(self._finished_returns[mask].tolist())
        self.recent_lengths.extend(self._finished_lengths[mask].tolist())
        for key in sorted(self._rollout_terms, key=list(self._finished_terms).index):
            sums = self._finished_terms[key]
            self.recent_term_returns.setdefault(key, deque(maxlen=RECENT_EPISODES)).extend(sums[mask].tolist())

    def metrics(self) -> dict[str, float | str]:
        """``episode/return_mean``, ``episode/length_mean`` and ``episode/<term>_return_mean`` over the recent
        episodes ("" before any has ended)."""
        row: dict[str, float | str] = {
            "episode/return_mean": float(np.mean(self.recent_returns)) if self.recent_returns else "",
            "episode/length_mean": float(np.mean(self.recent_lengths)) if self.recent_lengths else "",
        }
        for key, values in self.recent_term_returns.items():
            row[f"episode/{key}_return_mean"] = float(np.mean(values)) if values else ""
        return row

    def state_dict(self) -> dict:
        """The running sums (CPU copies), as a checkpoint's rank state keeps them."""
        return {"episode_return": self.episode_return.cpu().clone(),
                "episode_length": self.episode_length.cpu().clone(),
                "episode_terms": {k: v.cpu().clone() for k, v in self.term_sums.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.episode_return.copy_(state["episode_return"].to(self.device))
        self.episode_length.copy_(state["episode_length"].to(self.device))
        self.term_sums = {k: v.to(self.device).clone() for k, v in state.get("episode_terms", {}).items()}


class RunLog:
    """The run's ``metrics.csv`` and TensorBoard writer (rank 0 with a log_dir; otherwise nothing is written).

    Args:
        log_dir: run directory, or None.
        enabled: False on ranks other than 0.
        resume_iteration: on resume, rows of metrics.csv beyond this iteration are dropped.
    """

    def __init__(self, log_dir: Path | None, enabled: bool, resume_iteration: int | None = None):
        self.writer = None
        self.metrics: MetricsCSV | None = None
        if not enabled or log_dir is None:
            return
        from torch.utils.tensorboard import SummaryWriter

        log_dir.mkdir(parents=True, exist_ok=True)
        self.writer = SummaryWriter(str(log_dir))
        self.metrics = MetricsCSV(log_dir / "metrics.csv", resume_iteration)

    def write(self, row: dict[str, Any]) -> None:
        """One iteration's row: every number to TensorBoard (at step ``row["iteration"]``), the row to the CSV."""
        if self.writer is not None:
            for key, value in row.items():
                if key != "iteration" and isinstance(value, (int, float)):
                    self.writer.add_scalar(key, value, row["iteration"])
        if self.metrics is not None:
            self.metrics.append(row)

    def flush(self) -> None:
        if self.writer is not None:
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
