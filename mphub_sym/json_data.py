"""Numbers made fit for JSON, which has no NaN or infinity."""
from __future__ import annotations

import numpy as np

__all__ = ["json_safe"]


def json_safe(obj):
    """A copy of ``obj`` (dicts, lists and tuples walked) with numpy scalars as plain numbers and
    non-finite floats as None."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj
