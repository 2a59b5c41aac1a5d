"""Input checks shared by the physics modules: finite values and array shapes."""

import numpy as np


def finite(name, value):
    """Return `value` as a float array; raise ValueError naming `name` if any entry is NaN or infinite.

    Parameters
    ----------
    name : str
        What the value is, used in the message (e.g. "q", "trunk_mass").
    value : array_like
    """
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        where = tuple(int(i) for i in bad[0]) if arr.ndim else ()
        shown = arr[where] if arr.ndim else float(arr)
        raise ValueError(f"{name} must be finite, but {name}{list(where) if where else ''} = {shown}")
    return arr


def state_vector(name, value, size=9):
    """Return a finite float array whose last axis has `size` entries: one state or a batch."""
    arr = finite(name, value)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have shape ({size},) or (n, {size}), but has shape {arr.shape}")
    return arr
