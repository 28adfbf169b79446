"""The replay buffer of the online phase: the offline dataset, kept whole, plus online transitions.

Policy when full. The offline transitions are never overwritten: they stay in their own arrays
for the whole run. Online transitions go into a ring of `online_capacity` rows; only when that ring
is full does a new online transition replace the *oldest online* one. The default capacity is the
length of the online phase, so by default nothing is ever evicted. This differs on purpose from
FQL's single FIFO buffer of 2M rows (seohongpark/fql, `ReplayBuffer.create_from_initial_dataset`),
which on humanoidmaze (about 2M offline transitions) starts overwriting the offline data after about
a thousand online steps, so the "same objective" there silently becomes an online-only objective.

Sampling is uniform over everything stored (the offline loss keeps its meaning: the dataset is
simply growing), or balanced: half of every batch from the offline rows and half from the online
rows, as RLPD does (Ball et al., 2023).

Why host-side numpy. Each online step appends one row and samples one batch. Appending into a
device array would copy the whole buffer per step wherever buffer donation is unavailable (the
CPU backend), while a numpy row write is O(1) and gathering one batch on the host and sending it
costs a few hundred kilobytes per update. The offline arrays are referenced, not copied, so
humanoidmaze's 2M rows are held once.

Persistence. Online data only grows, so it is saved as append-only chunks
(`online-<first>-<end>.npz`, online-step indices, written atomically) covering the rows added since
the previous save; a resumed run rebuilds the ring by replaying the chunks up to its checkpoint,
which gives the same contents whatever was evicted on the way.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

import numpy as np

from codrift.data.dataset import Dataset
from codrift.data.files import save_npz_atomic

KEYS = Dataset.KEYS
_CHUNK = re.compile(r"online-(\d+)-(\d+)\.npz$")


def fingerprint(dataset: Dataset) -> str:
    """A short content hash of a dataset, so a resumed run can refuse a different offline dataset."""
    digest = hashlib.blake2b(digest_size=16)
    for key in KEYS:
        array = np.ascontiguousarray(dataset.arrays[key])
        digest.update(f"{key}{array.shape}{array.dtype}".encode())
        digest.update(array.data)
    return digest.hexdigest()


class ReplayBuffer:
    """Offline rows (read-only, never evicted) followed by a ring of `online_capacity` online rows."""

    def __init__(self, offline: Dataset, online_capacity: int) -> None:
        if online_capacity < 1:
            raise ValueError(f"online_capacity must be >= 1, got {online_capacity}")
        self.offline = offline.arrays
        self.offline_size = len(offline)
        self.online_capacity = int(online_capacity)
        # Grown by doubling up to the capacity, so a large capacity costs memory only once used
        # (a million pixel transitions would be ~25 GB).
        initial = min(self.online_capacity, 1024)
        self.online = {k: np.zeros((initial, *v.shape[1:]), dtype=v.dtype) for k, v in self.offline.items()}
        self.online_added = 0  # online transitions ever added (evicted ones included)

    def _reserve(self, rows: int) -> None:
        allocated = len(self.online["observations"])
        if rows <= allocated or allocated == self.online_capacity:
            return
        # Before the ring first wraps, its rows are slots [0, online_added): a prefix copy keeps them.
        size = min(self.online_capacity, max(rows, 2 * allocated))
        for key, old in self.online.items():
            grown = np.zeros((size, *old.shape[1:]), dtype=old.dtype)
            grown[:allocated] = old
            self.online[key] = grown

    @property
    def online_size(self) -> int:
        return min(self.online_added, self.online_capacity)

    def __len__(self) -> int:
        return self.offline_size + self.online_size

    def add(self, transition: dict[str, np.ndarray]) -> None:
        self._reserve(self.online_added + 1)
        slot = self.online_added % self.online_capacity
        for key in KEYS:
            self.online[key][slot] = transition[key]
        self.online_added += 1

    def extend(self, rows: dict[str, np.ndarray]) -> None:
        """Append many rows in order, exactly as that many `add` calls would."""
        count = len(rows["observations"])
        self._reserve(self.online_added + count)
        slots = (self.online_added + np.arange(count)) % self.online_capacity
        # Only the last `capacity` rows survive; writing just those keeps slot order unambiguous.
        keep = slice(max(0, count - self.online_capacity), count)
        for key in KEYS:
            self.online[key][slots[keep]] = rows[key][keep]
        self.online_added += count

    def online_rows(self, first: int, end: int) -> dict[str, np.ndarray]:
        """Online transitions number `first` to `end - 1` (in order of arrival), if still stored."""
        if first < self.online_added - self.online_size or end > self.online_added or first > end:
            raise ValueError(f"online rows [{first}, {end}) are not all in the buffer "
                             f"(it holds [{self.online_added - self.online_size}, {self.online_added}))")
        slots = np.arange(first, end) % self.online_capacity
        return {k: v[slots] for k, v in self.online.items()}

    def sample(self, batch_size: int, rng: np.random.Generator, balanced: bool = False) -> dict[str, np.ndarray]:
        """`batch_size` rows; uniform over all stored rows, or (balanced) half offline, half online."""
        online_size = self.online_size
        if balanced and online_size:
            half = batch_size // 2
            offline_idx = rng.integers(0, self.offline_size, size=batch_size - half)
            online_idx = rng.integers(0, online_size, size=half)
            return {k: np.concatenate([self.offline[k][offline_idx], self.online[k][online_idx]]) for k in KEYS}
        idx = rng.integers(0, self.offline_size + online_size, size=batch_size)
        from_online = idx >= self.offline_size
        batch = {}
        for key in KEYS:
            out = np.empty((batch_size, *self.offline[key].shape[1:]), dtype=self.offline[key].dtype)
            out[~from_online] = self.offline[key][idx[~from_online]]
            out[from_online] = self.online[key][idx[from_online] - self.offline_size]
            batch[key] = out
        return batch


def chunk_ranges(directory: str | os.PathLike) -> list[tuple[int, int, Path]]:
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = [(int(m.group(1)), int(m.group(2)), p) for p in directory.iterdir() if (m := _CHUNK.match(p.name))]
    return sorted(found)


def save_online_chunk(directory: str | os.PathLike, buffer: ReplayBuffer, first: int) -> None:
    """Write the online rows added since online row `first` (the previous save) as one chunk file."""
    end = buffer.online_added
    if end > first:
        rows = buffer.online_rows(first, end)
        save_npz_atomic(Path(directory) / f"online-{first:010d}-{end:010d}.npz", rows, compress=False)


def restore_online(directory: str | os.PathLike, buffer: ReplayBuffer, upto: int) -> None:
    """Refill an empty buffer's online ring from the chunks covering online rows [0, upto); chunks
    past `upto` (written after the checkpoint that is being resumed) are deleted."""
    if buffer.online_added:
        raise ValueError("restore_online needs a buffer without online rows")
    for first, end, path in chunk_ranges(directory):
        if first >= upto:
            path.unlink()
            continue
        if first != buffer.online_added or end > upto:
            raise ValueError(f"replay chunks in {directory} do not tile online rows [0, {upto}) "
                             f"(found {path.name} after row {buffer.online_added}); the run directory is damaged")
        with np.load(path) as rows:
            buffer.extend({k: rows[k] for k in KEYS})
    if buffer.online_added != upto:
        raise FileNotFoundError(f"replay chunks in {directory} hold {buffer.online_added} online rows, but the "
                                f"checkpoint was taken after {upto}; the run directory is incomplete")


def save_state(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    """Small per-checkpoint state of the online phase (counters, the running episode), atomically."""
    save_npz_atomic(Path(path), arrays, compress=False)
