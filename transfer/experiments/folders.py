"""Run folders: stage bookkeeping, the metrics log, the commands that worked on a run.

A run folder holds ``config.json`` (the resolved configuration), ``commands.json`` (the command
that started it, then each that resumed it), ``metrics.jsonl``,
``stages/*`` (checkpoints, the final policies in ``policies/`` and one ``done.json`` per finished
stage), ``rewards.json`` (registry references of the learned rewards, each read-out's),
``reward_artifacts/NAME`` (copies of those rewards, so that the folder stands alone), ``results.json``,
``report.md``, ``agreement.json`` (``transfer.agreement``) and ``curves.png``. Every
stage checkpoints as it goes and is skipped once done, so ``--resume RUN_DIR`` continues a run
killed at any moment without redoing finished work.
"""

from __future__ import annotations

import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import assets
from rewards import storage
from transfer.common import metrics
from transfer.common.metrics import write_jsonl
from transfer.common.rollouts import Demonstrations
from transfer.experiments.config import ExperimentError, PipelineConfig
from transfer.recording.mcap_files import McapFormatError, read_demonstrations


def load_demos(path: str, episodes: int | None = None) -> Demonstrations:
    """Demonstrations from a safetensors file (``transfer.expert``) or an MCAP recording; only
    the first ``episodes`` of them when given. A shipped file recorded by a run made in another
    checkout or worktree is found in this one (``assets.locate``), so a moved run resumes."""
    try:
        if Path(path).suffix == ".mcap":
            demos = read_demonstrations(assets.locate(path))
        else:
            demos = Demonstrations.load(assets.locate(path))
        return demos if episodes is None else demos.first(episodes)
    except (storage.CorruptFileError, McapFormatError, ValueError) as error:
        raise ExperimentError(f"--demos {path}: {error}") from None


class Run:
    """A run folder: stage bookkeeping, metrics log, progress."""

    def __init__(self, config: PipelineConfig, run_dir: Path, progress: bool, prog: str) -> None:
        self.config, self.dir, self.progress = config, run_dir, progress
        # Every command that worked on the run, the one that started it first.
        commands, wall = run_dir / "commands.json", run_dir / "wall_time.json"
        earlier = storage.read_json(commands) if commands.exists() else []
        if not isinstance(earlier, list) or not all(isinstance(c, str) for c in earlier):
            raise ExperimentError(f"{commands}: not a list of commands")
        seconds = storage.read_json(wall) if wall.exists() else {"seconds": 0.0}
        if not isinstance(seconds, dict) or type(seconds.get("seconds")) not in (int, float):
            raise ExperimentError(f"{wall}: not a record of seconds")
        self.previous_wall_time = float(seconds["seconds"])
        self.commands = [*earlier, shlex.join([*prog.split(), *sys.argv[1:]])]
        storage.atomic_write_json(commands, self.commands)
        self.log_path = run_dir / "metrics.jsonl"
        self.log = write_jsonl(self.log_path)
        self.started = time.time()

    def wall_time(self) -> float:
        """Seconds of work on this run, over every process that worked on it; saved at every
        checkpoint and stage end, so that a killed process's time up to its last checkpoint
        counts (was: only up to its last finished stage, which lost hours of a long stage)."""
        total = self.previous_wall_time + time.time() - self.started
        storage.atomic_write_json(self.dir / "wall_time.json", {"seconds": total})
        return total

    def stage_dir(self, name: str) -> Path:
        return self.dir / "stages" / name

    def done(self, name: str) -> dict[str, Any] | None:
        path = self.stage_dir(name) / "done.json"
        return storage.read_json(path) if path.exists() else None

    def finish(self, name: str, result: dict[str, Any]) -> dict[str, Any]:
        storage.atomic_write_json(self.stage_dir(name) / "done.json", result)
        self.wall_time()
        return result

    def restart_log(self, stage: str) -> None:
        """Cut the metrics log back to before ``stage``'s first record, for a stage starting
        over (its checkpoints lost, e.g. with a machine): otherwise the log would hold two
        attempts at it, which differ wherever the machine did."""
        path = self.log_path
        if not path.exists():
            return
        position = 0
        with path.open("rb") as file:
            for line in file:
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    record = None
                if isinstance(record, dict) and record.get("stage") == stage:
                    metrics.truncate(path, position)
                    return
                position += len(line)

    def say(self, message: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)
