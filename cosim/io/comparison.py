"""Reading the file of ``cosim compare-traffic`` (SUMO against the CA): its own small layout.

The comparison file holds, per source (``sumo``, ``ca``), the sampled traffic quantities (``time``,
``on_bridge``, ``bridge_weight`` [N], ``heavy_on_bridge``, ``gap`` [m], ``headway`` [s], ``lane_share``,
``speed/<class>`` [m/s]) and, with a density sweep, the fundamental diagrams under ``fd/`` (``density``
[veh/km/lane]: the density the ring held, its whole number of vehicles, so that flow = density x speed;
``density_requested``: the sweep's value; ``<source>_flow`` [veh/h/lane], ``<source>_speed`` [m/s]); written by
:func:`cosim.pipeline.compare.compare_traffic`.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np


def load_comparison(path: str | Path) -> dict[str, np.ndarray]:
    """Every dataset of a comparison file, by its path inside the file (``"fd/density"``, ``"sumo/gap"``).

    Raises
    ------
    FileNotFoundError
        "comparison file not found: PATH".
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"comparison file not found: {path}")
    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as h5:
        h5.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def members(data: dict[str, np.ndarray], group: str) -> list[str]:
    """The names directly under ``group`` in a loaded comparison (``members(d, "sumo/speed")``)."""
    prefix = group.rstrip("/") + "/"
    return sorted({k[len(prefix):].split("/")[0] for k in data if k.startswith(prefix)})
