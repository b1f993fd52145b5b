"""cosim: SUMO-coupled bridge--traffic co-simulation for bridge decks.

The package keeps the physics (bridge, vehicles, road, integrator) apart from
its adapters (SUMO, files, plots).  All quantities inside are SI units.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
