"""``cosim modes``: solve (or load) the bridge modes, print the modal table, plot the mode shapes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from cosim.bridge.modal import DOF_NAMES, ModalModel
from cosim.pipeline.bridge import modal_model_from_config

REPORT_TABLE_3_1 = (
    # mode, f [Hz], T [s], Ux, Uy, Uz, Rx, Ry, Rz (report Table 3.1, SAP2000 units), kind from Fig. 3.2b
    (1, 1.704, 0.587, 43981, 0, 0, -1, 24047, -1, "longitudinal"),
    (2, 5.425, 0.184, 0, 7, 11111, 10, -93, -36, "vertical"),
    (3, 5.637, 0.177, 0, -899, 13, -66048, 158, -28, ""),
    (4, 6.513, 0.154, 0, -57, -420, 216, 343, 354, ""),
    (5, 7.584, 0.132, -2, -37270, 36, 33991, 1170, 2704, ""),
    (6, 8.175, 0.122, -1, 4309, 14, -17730, 558, -653, ""),
    (7, 8.428, 0.119, -1066, 59, 81, 521, 708241, -802, ""),
    (8, 8.611, 0.116, -9, -117, -160, -1578, 5510, 116728, ""),
    (9, 9.024, 0.111, 2, 88, 35428, 2733, -1241, 595, ""),
    (10, 9.118, 0.110, 2, 4751, -439, 192147, -304, 1699, ""),
)
"""The report's Table 3.1 (SAP2000 model of the prototype)."""


def modal_table(mm: ModalModel) -> dict:
    """The JSON modal table: frequencies_hz, periods_s, participation (m x 6), mode_kind."""
    part = np.where(np.isfinite(mm.participation), mm.participation, np.nan)
    return {
        "frequencies_hz": [float(f) for f in mm.frequencies],
        "periods_s": [float(t) for t in mm.periods],
        "participation": [[None if not np.isfinite(v) else float(v) for v in row] for row in part],
        "mode_kind": list(mm.mode_kind),
    }


def format_table(mm: ModalModel, with_report: bool) -> str:
    """Human-readable modal table (our modes; the report's Table 3.1 beside them for the prototype)."""
    head = f"{'Mode':>4} {'f [Hz]':>8} {'T [s]':>7}  {'kind':<12}" + "".join(f"{n:>8}" for n in DOF_NAMES)
    head += "   (effective mass [%])"
    if with_report:
        head += f" | {'report':>6} {'f [Hz]':>7} {'T [s]':>6}  kind"
    lines = [head, "-" * len(head)]
    with np.errstate(invalid="ignore", divide="ignore"):  # a DOF without mass (a beam's Ux, ...): shown as "-"
        ratio = 100.0 * mm.effective_mass / mm.total_mass[None]
        tot = 100.0 * np.nansum(mm.effective_mass, axis=0) / mm.total_mass
    for k in range(mm.n_modes):
        row = f"{k + 1:>4} {mm.frequencies[k]:8.3f} {mm.periods[k]:7.3f}  {mm.mode_kind[k]:<12}"
        row += "".join(f"{v:8.2f}" if np.isfinite(v) else f"{'-':>8}" for v in ratio[k])
        row += " " * 23
        if with_report and k < len(REPORT_TABLE_3_1):
            r = REPORT_TABLE_3_1[k]
            row += f" | {r[0]:>6} {r[1]:7.3f} {r[2]:6.3f}  {r[9]}"
        lines.append(row)
    lines.append("-" * len(head))
    lines.append(f"{'sum':>4} {'':>8} {'':>7}  {'':<12}" + "".join(f"{v:8.2f}" if np.isfinite(v) else f"{'-':>8}" for v in tot))
    lines.append("participation factors Gamma = phi^T M r [kg^0.5; kg^0.5 m], rotations about the global origin:")
    for k in range(min(mm.n_modes, 10)):
        lines.append(f"{k + 1:>4} " + " ".join(f"{v:11.4g}" for v in mm.participation[k]))
    return "\n".join(lines)


N_PLOTS = 10
"""Mode shapes plotted by ``cosim modes -d DIR`` (the first ten, as :func:`cosim.viz.modes.plot_modes`)."""


def plot_files(plot_dir: str | Path, n_modes: int | None = None) -> list[Path]:
    """The files ``cosim modes -d DIR`` writes: ``mode_01.png`` .. and ``modes_overview.png``.

    Parameters
    ----------
    plot_dir
        The plot folder.
    n_modes
        Modes of the bridge when known (None: as many as are ever plotted, :data:`N_PLOTS`).
    """
    n = N_PLOTS if n_modes is None else min(N_PLOTS, n_modes)
    out = Path(plot_dir)
    return [out / f"mode_{k + 1:02d}.png" for k in range(n)] + [out / "modes_overview.png"]


def _known_modes(scenario) -> int | None:
    """Modes the bridge will have, when the scenario says so without solving (else None)."""
    b = scenario.bridge
    if b.model == "modal-file" or b.max_frequency is not None or b.n_modes is None:
        return None
    return int(b.n_modes)


def check_outputs(scenario, plot_dir: str | Path | None = None, export: str | Path | None = None,
                  overwrite: bool = False) -> None:
    """Refuse to replace what ``cosim modes`` would write, before any mode is solved.

    Parameters
    ----------
    scenario
        :class:`cosim.scenario.model.Scenario`.
    plot_dir, export
        As :func:`run_modes`.
    overwrite
        Allow replacing existing files (then nothing is checked).

    Raises
    ------
    OutputExistsError
        ``export`` exists, or ``plot_dir`` already holds a file the plots would be written to.
    """
    from cosim.io.writer import OutputExistsError

    if overwrite:
        return
    if export and Path(export).exists():
        raise OutputExistsError(f"{export} exists; pass --overwrite to replace it")
    if plot_dir:
        taken = [p for p in plot_files(plot_dir, _known_modes(scenario)) if p.exists()]
        if taken:
            more = f" (and {len(taken) - 1} more plot files)" if len(taken) > 1 else ""
            raise OutputExistsError(f"{taken[0]} exists{more}; pass --overwrite to replace the mode-shape plots "
                                    f"in {plot_dir}")


def run_modes(scenario, json_out: bool = False, plot_dir: str | Path | None = None,
              export: str | Path | None = None, overwrite: bool = False) -> int:
    """Run ``cosim modes`` for a loaded scenario.

    Parameters
    ----------
    scenario
        :class:`cosim.scenario.model.Scenario`.
    json_out
        Print only the JSON modal table.
    plot_dir
        Folder for mode-shape plots (None: no plots): ``mode_01.png`` .. ``mode_10.png`` (at most the
        first :data:`N_PLOTS` modes) and ``modes_overview.png``.
    export
        Write the modes to this HDF5 modal file (None: no export).
    overwrite
        Replace an existing ``export`` file and existing plots.  Without it an existing ``export`` file,
        or a plot file that would be written, is refused before any mode is solved.

    Returns
    -------
    Exit status 0.

    Raises
    ------
    OutputExistsError
        An output exists and ``overwrite`` is false (:func:`check_outputs`).
    """
    check_outputs(scenario, plot_dir, export, overwrite)
    mm = modal_model_from_config(scenario.bridge, scenario.base_dir)
    if json_out:
        json.dump(modal_table(mm), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"{mm.n_modes} modes of the {scenario.bridge.model} bridge ({mm.source})")
        print(format_table(mm, with_report=scenario.bridge.model == "prototype"))
    if export:
        from cosim.bridge.modal_io import write_modal

        path = write_modal(mm, export)
        if not json_out:
            print(f"modes written to {path}")
    if plot_dir:
        from cosim.viz.modes import plot_modes

        files = plot_modes(mm, plot_dir, n=N_PLOTS)
        if not json_out:
            print(f"{len(files)} plots written to {plot_dir}")
    return 0
