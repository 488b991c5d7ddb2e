"""Many tracks' angle sequences through the refiner at once: sequences padded to a length of their
own and batched by it, and the refiner model itself (numpy on CPU, torch elsewhere)."""

from __future__ import annotations

import numpy as np

from jarfix.refine.windows import default_model, refine_angles_many
from jarfix.settings import DEFAULT_STRIDE

REFINER_BATCH = 256  # windows per forward pass: bounds the attention's memory (4 heads x 100 x 100 each)


def refiner_model(settings):
    """The shipped refiner ``settings.refiner_weights``: numpy on CPU (no torch import), else torch
    with ``settings.threads`` threads."""
    if settings.device != "cpu":
        import torch

        threads = settings.threads or _idle_cores()
        if torch.get_num_threads() != threads:
            torch.set_num_threads(threads)
    return default_model(settings.device, settings.refiner_weights)


def _idle_cores() -> int:
    """Threads for the refiner: the cores not already busy. Its GRUs take many small steps, and
    threads that wait on a loaded core made it 10x slower on a busy 2-core machine (docs/speed.md)."""
    import os

    cores = os.cpu_count() or 1
    try:
        busy = os.getloadavg()[0]
    except OSError:
        busy = cores - 1
    return max(1, min(cores, cores - int(busy)))  # measured idle: 2 threads 1.4x faster than 1


def refiner_window(settings) -> int:
    """The window of the refiner in use: ``settings.refiner``'s, else the shipped one's."""
    return settings.refiner.window if settings.refiner is not None else refiner_model(settings).config.window


def padded_length(length: np.ndarray, window: int) -> np.ndarray:
    """The length a sequence is padded to for the refiner: rounded up to a multiple of an eighth of
    its power of two (at most 12.5 % longer), but not beyond the window if it fits in one. It
    depends on the sequence alone, so a track's result does not depend on which other tracks share
    its batch (or on the number of worker processes)."""
    length = np.asarray(length)
    step = 2 ** np.maximum(np.floor(np.log2(np.maximum(length, 1))).astype(int) - 3, 0)
    padded = -(-length // step) * step
    return np.where(length <= window, np.minimum(padded, window), padded)


def refine_many(angles: list[np.ndarray], observed: list[np.ndarray], settings) -> list[np.ndarray]:
    """Refine the (N_i, G_i) angle sequences of many tracks: sequences are padded (unobserved) to
    :func:`padded_length` and those of one padded length go through the refiner together, which is
    many times faster than one small batch per track."""
    window = settings.window or refiner_window(settings)
    # all of a track's sequences have its length, so they go into one group, one block of rows
    padded = padded_length(np.array([a.shape[1] for a in angles], dtype=int), window)
    out = [np.empty_like(a) for a in angles]
    groups = []
    for t in np.unique(padded):
        members = [i for i in np.flatnonzero(padded == t).tolist() if len(angles[i])]
        if not members:
            continue
        first = np.cumsum([0] + [len(angles[i]) for i in members])
        blocks = list(zip(members, first[:-1], first[1:]))  # (track, its first row, the row after its last)
        x = np.full((first[-1], t), np.nan)
        ok = np.zeros((first[-1], t), bool)
        for i, start, stop in blocks:
            g = angles[i].shape[1]
            x[start:stop, :g], ok[start:stop, :g] = angles[i], observed[i]
        groups.append((blocks, x, ok))
    if settings.refiner is not None:  # another refiner plugged in (jarfix.settings.Settings.refiner)
        refined = [settings.refiner(x, ok) for _, x, ok in groups]
    else:  # all lengths in one pass of the model (its GRUs step through them together)
        refined = [
            r.angles
            for r in refine_angles_many(
                [(x, ok) for _, x, ok in groups],
                model=refiner_model(settings),
                window=settings.window,
                stride=min(settings.stride or DEFAULT_STRIDE, window),
                device=settings.device,
                batch_size=REFINER_BATCH,
            )
        ]
    for (members, _, _), r in zip(groups, refined):
        for i, start, stop in members:
            out[i][:] = r[start:stop, : angles[i].shape[1]]
    return out
