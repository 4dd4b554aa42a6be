"""results/NAME/: the files of a run, written so that nothing finished is ever lost or duplicated.

- `cells.jsonl`: one line per finished cell, appended by the parent process only (one `write` of a
  whole line, flushed and fsynced) after the cell is complete: the line is the cell's commit mark.
  A torn last line (power cut mid-write) is dropped on the next open before anything is appended.
- `cells/<variant>-s<seed>-<hash>.episodes.jsonl`: a cell's episodes, written to a temporary file and
  renamed into place before its cells.jsonl line.
- `episodes.jsonl`: every finished cell's episodes of the current config, rebuilt (temporary file +
  rename) from the per-cell files after every cell.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable

__all__ = ["ResultStore", "atomic_write_text", "dumps"]


def _finite(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def dumps(obj: Any) -> str:
    """Strict JSON (NaN / inf as null), one line."""
    return json.dumps(_finite(obj), sort_keys=True, allow_nan=False, default=str)


def atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class ResultStore:
    def __init__(self, out_dir: Path):
        self.out_dir = Path(out_dir)
        self.cells_path = self.out_dir / "cells.jsonl"
        self.episodes_path = self.out_dir / "episodes.jsonl"
        self.cell_dir = self.out_dir / "cells"

    # ------------------------------------------------------------------ cells.jsonl
    def _repair_tail(self) -> None:
        """Drop a torn last line (no newline at the end), so the next append starts a line of its own."""
        if not self.cells_path.exists():
            return
        data = self.cells_path.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data[: data.rfind(b"\n") + 1]
            with open(self.cells_path, "r+b") as fh:
                fh.truncate(len(keep))

    def records(self) -> list[dict[str, Any]]:
        """Every complete line of cells.jsonl (a torn last line is ignored)."""
        if not self.cells_path.exists():
            return []
        out = []
        for line in self.cells_path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
        return out

    def finished(self) -> set[tuple[str, int, str]]:
        return {(r["variant"], int(r["seed"]), r["config_hash"]) for r in self.records()}

    def episode_file(self, variant: str, seed: int, config_hash: str) -> Path:
        return self.cell_dir / f"{variant.replace('/', '_')}-s{seed}-{config_hash}.episodes.jsonl"

    def add(self, record: dict[str, Any], episodes: Iterable[dict[str, Any]]) -> None:
        """Commit a finished cell: its episodes file first, then its cells.jsonl line."""
        episodes = list(episodes)
        path = self.episode_file(record["variant"], int(record["seed"]), record["config_hash"])
        atomic_write_text(path, "".join(dumps(e) + "\n" for e in episodes))
        record = {**record, "episodes_file": str(path.relative_to(self.out_dir))}
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._repair_tail()
        line = (dumps(record) + "\n").encode()
        fd = os.open(self.cells_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)
            os.fsync(fd)
        finally:
            os.close(fd)

    # ------------------------------------------------------------------ episodes
    def current(self, keys: set[tuple[str, int, str]]) -> list[dict[str, Any]]:
        """The cells.jsonl records of `keys` (the current config), one per key (the first)."""
        seen, out = set(), []
        for r in self.records():
            key = (r["variant"], int(r["seed"]), r["config_hash"])
            if key in keys and key not in seen:
                seen.add(key)
                out.append(r)
        return out

    def episodes(self, records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
        rows = []
        for r in records:
            path = self.out_dir / r["episodes_file"]
            rows += [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        return rows

    def rebuild_episodes(self, records: list[dict[str, Any]]) -> list[dict[str, Any]]:
        rows = self.episodes(records)
        atomic_write_text(self.episodes_path, "".join(dumps(e) + "\n" for e in rows))
        return rows
