"""A long bench's finished batches on disk, so a run that is cut off resumes where it stopped.

``BatchCheckpoint(path, config)`` keeps one JSON line per finished batch after a header line holding
the run's ``config`` (what decides its results: methods, objects, yaws, weights). Running the same
command again reads the batches already done and runs only the rest; a checkpoint written for another
``config`` is an error (nothing is overwritten). A last line cut off mid-write (the machine stopped)
is dropped, with its batch run again. ``finish()`` removes the file once the full report is written.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np


def _plain(x):
    """json.dumps' fallback for numpy values in a trial row."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"{type(x).__name__} is not JSON serializable")


class BatchCheckpoint:
    def __init__(self, path: str | Path, config: dict):
        self.path = Path(path)
        self.config = json.loads(json.dumps(config, default=_plain))  # as it reads back (tuples -> lists)
        self.dropped_partial_line = False
        self._done: dict[str, list[dict]] = {}
        if self.path.exists():
            self._read()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._append({"config": self.config})

    @staticmethod
    def key(batch) -> str:
        """A batch's identity in the file: its parts joined (e.g. method|object)."""
        return "|".join(str(b) for b in batch)

    def _read(self) -> None:
        lines = self.path.read_text().splitlines()
        try:
            header = json.loads(lines[0]) if lines else None
        except json.JSONDecodeError:
            header = None
        if not isinstance(header, dict) or "config" not in header:
            raise ValueError(f"{self.path} is not a bench checkpoint (no config line); move it away or "
                             "choose another --json")
        if header["config"] != self.config:
            diff = sorted(k for k in set(header["config"]) | set(self.config)
                          if header["config"].get(k) != self.config.get(k))
            raise ValueError(f"{self.path} holds a run with other settings ({', '.join(diff)} differ); delete it "
                             "to start afresh, or choose another --json")
        for i, line in enumerate(lines[1:], start=2):
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                if i == len(lines):  # cut off while being written: that batch runs again
                    self.dropped_partial_line = True
                    self._rewrite(lines[:-1])
                    break
                raise ValueError(f"{self.path} line {i} is not JSON; the checkpoint is damaged") from None
            self._done[entry["batch"]] = entry["rows"]

    def _rewrite(self, lines: list[str]) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text("".join(f"{ln}\n" for ln in lines))
        os.replace(tmp, self.path)

    def _append(self, entry: dict) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(entry, default=_plain) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def done(self) -> dict[str, list[dict]]:
        """{batch key: its rows} for the batches already finished."""
        return dict(self._done)

    def add(self, batch, rows: list[dict]) -> None:
        k = self.key(batch)
        rows = json.loads(json.dumps(rows, default=_plain))
        self._append({"batch": k, "rows": rows})
        self._done[k] = rows

    def finish(self) -> None:
        self.path.unlink(missing_ok=True)
