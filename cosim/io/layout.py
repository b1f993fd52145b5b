"""The results file contract (format version 1): every group, dataset and attribute, with units.

This module is the one owner of what a results file holds.  The writers (``cosim run``:
:mod:`cosim.pipeline.setup`, :mod:`cosim.pipeline.run`, :mod:`cosim.response.recorders`,
:mod:`cosim.response.envelope`, :mod:`cosim.response.traffic`; ``cosim traffic``:
:mod:`cosim.pipeline.traffic_only`; the root attributes: :mod:`cosim.io.writer`) name their datasets
through the specs below, and :class:`cosim.io.reader.Results` reads them through the same specs, so a
path, a unit or a dtype is written down once.  ``docs/results_file.md`` is generated from this module
(:func:`markdown`; a test keeps the two equal).

Conventions
-----------
* SI units throughout; every dataset carries a ``units`` attribute (:attr:`Dataset.units`), a
  compound table one JSON object mapping column to unit.  ``-`` marks a dimensionless number, an id,
  a count or text.
* Time ``t = 0`` is the end of the traffic warm-up.  ``nt`` is the number of output samples
  (``output.rate``; the datasets with ``clock = "output"``), ``ntt`` the number of traffic steps
  recorded (``clock = "traffic"``).
* Shape symbols: ``m`` modes, ``N`` deck nodes, ``E`` deck elements, ``nx`` x ``ny`` the deck grid,
  ``n`` / ``e`` / ``p`` / ``v`` the nodes, elements, points and vehicles with histories, ``w`` wheels,
  ``nc`` vehicle classes, ``nveh`` vehicles seen, ``nrow`` trajectory rows, ``nwv`` vehicles with
  wheel-load statistics, ``ncl`` classes of the wheel-load summary.

This module imports only the standard library, so every package may use it (the physics packages
as well: it does not bring h5py in).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

FORMAT_VERSION = 1
"""Version of the results file format described here (root attribute ``format_version``)."""

UNITS = "units"
"""Name of the attribute every dataset carries with its unit (a JSON object column -> unit for tables)."""

#: Kinds of results file (root attribute ``kind``): the coupled run and the traffic-only run.
KINDS = ("cosim", "traffic")

#: Names of the displacement components (last axis of the node, point and envelope displacements).
DISPLACEMENT_COMPONENTS = ("vertical", "lateral", "torsional")
#: Units of the displacement components.
DISPLACEMENT_UNITS = ("m", "m", "rad")
#: Surfaces of the element stresses (axis ``surface``).
SURFACES = ("top", "bottom")
#: Stress components of the element stresses (last axis).
STRESS_COMPONENTS = ("sigma_xx", "sigma_yy", "tau_xy")
#: Cycle countings with their own damage dataset ``/fatigue/damage_per_hour_<counting>``.
COUNTINGS = ("passage", "rainflow")


# ----------------------------------------------------------------------------------------------
# the spec types
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Attr:
    """One HDF5 attribute of a group or dataset.

    Attributes
    ----------
    name
        Attribute name.
    type
        Value type: ``str``, ``int``, ``float``, ``bool`` or an array of them (``float[]``, ...).
    units
        Unit of the value (``-`` for text, flags, counts and dimensionless numbers).
    doc
        What it holds.
    when
        When it is present ("" = in every file of the kinds of its group).
    value
        The fixed value written by the writers (dataset attributes such as ``components``), or None
        when the writer supplies it.
    """

    name: str
    type: str
    units: str = "-"
    doc: str = ""
    when: str = ""
    value: Any = None


@dataclass(frozen=True)
class Column:
    """One column of a compound table: name, numpy dtype, unit [SI] and meaning."""

    name: str
    dtype: str
    units: str
    doc: str = ""


@dataclass(frozen=True)
class Dataset:
    """One dataset of the results file.

    Attributes
    ----------
    path
        Path from the root, without the leading ``/`` (``"nodes/displacement"``).
    units
        Value of the ``units`` attribute (for a table: built from :attr:`columns`).
    shape
        Symbols of the axis lengths, e.g. ``("nt", "n", "3")`` (module docstring).
    axes
        Meaning of every axis, e.g. ``("time", "node", "component")``.
    dtype
        numpy dtype string of the elements (``"f8"``, ``"i8"``, ``"i4"``, ``"S16"``; ``"compound"``
        for a table).
    doc
        What it holds.
    attrs
        Attributes besides ``units``.
    columns
        Columns of a compound table (empty otherwise).
    clock
        ``"output"`` (grows at the output rate with ``/time``), ``"traffic"`` (grows at the traffic
        step with ``/traffic/time``) or "" (written once).  Growing datasets of a partial file may have
        been flushed to different lengths.
    kinds
        File kinds that hold it (root attribute ``kind``).
    when
        When it is present ("" = in every file of its kinds).
    """

    path: str
    units: str
    shape: tuple[str, ...]
    axes: tuple[str, ...]
    dtype: str
    doc: str
    attrs: tuple[Attr, ...] = ()
    columns: tuple[Column, ...] = ()
    clock: str = ""
    kinds: tuple[str, ...] = ("cosim",)
    when: str = ""

    @property
    def name(self) -> str:
        """Last path component."""
        return self.path.rsplit("/", 1)[-1]

    @property
    def group(self) -> str:
        """Path of the parent group ("" for the root)."""
        return self.path.rsplit("/", 1)[0] if "/" in self.path else ""

    @property
    def fixed_attrs(self) -> dict[str, Any]:
        """The attributes with a fixed value, as the writers store them (tuples as lists)."""
        return {a.name: list(a.value) if isinstance(a.value, tuple) else a.value
                for a in self.attrs if a.value is not None}

    def attr(self, name: str) -> Attr:
        """The declared attribute ``name``; KeyError if this dataset has none of that name."""
        for a in self.attrs:
            if a.name == name:
                return a
        raise KeyError(f"/{self.path} declares no attribute {name!r}")

    def key(self, name: str) -> str:
        """``name`` after checking that it is a declared attribute (for readers)."""
        return self.attr(name).name

    def column(self, name: str) -> str:
        """``name`` after checking that it is a column of this table (for readers)."""
        if not any(c.name == name for c in self.columns):
            raise KeyError(f"/{self.path} has no column {name!r}")
        return name

    def column_dtype(self) -> list[tuple[str, str]]:
        """numpy dtype description of a table: ``[(column, dtype), ...]``."""
        return [(c.name, c.dtype) for c in self.columns]


@dataclass(frozen=True)
class Group:
    """One group of the results file and its attributes (``path = "/"`` for the root)."""

    path: str
    doc: str
    attrs: tuple[Attr, ...] = ()
    kinds: tuple[str, ...] = ("cosim",)
    when: str = ""

    def attr(self, name: str) -> Attr:
        """The declared attribute ``name``; KeyError if the group has none of that name."""
        for a in self.attrs:
            if a.name == name:
                return a
        raise KeyError(f"group {self.path!r} declares no attribute {name!r}")

    def key(self, name: str) -> str:
        """``name`` after checking that it is a declared attribute (for readers)."""
        return self.attr(name).name

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the declared attributes."""
        return tuple(a.name for a in self.attrs)


def _table(path: str, rows: str, columns: tuple[Column, ...], doc: str, **kw: Any) -> Dataset:
    """A compound table of ``rows`` rows: the ``units`` attribute is the JSON object column -> unit."""
    units = json.dumps({c.name: c.units for c in columns})
    return Dataset(path, units, (rows,), ("row",), "compound", doc, columns=columns, **kw)


BOTH = ("cosim", "traffic")
_SUMO = 'traffic_source = "sumo" or "site"'
_SITE = 'traffic_source = "site"'
_DECK = "output.deck = true"

# ----------------------------------------------------------------------------------------------
# groups and their attributes
# ----------------------------------------------------------------------------------------------

ROOT = Group("/", "Provenance and status of the run.", kinds=BOTH, attrs=(
    Attr("format_version", "int", doc="results file format version (1)"),
    Attr("cosim_version", "str", doc="version of cosim that wrote the file"),
    Attr("scenario", "str", doc="full TOML text of the effective scenario (after --set overrides)"),
    Attr("created", "str", doc="creation time, ISO 8601, UTC"),
    Attr("complete", "bool", doc="true only for a run that finished cleanly; a file renamed from "
                                 "NAME.partial.h5 after the last write"),
    Attr("error", "str", doc="error of a failed run (type: message)", when="complete = false"),
    Attr("wall_time_s", "float", "s", "wall-clock time from opening the file to closing it (a resumed run: of the "
         "resuming process)"),
    Attr("kind", "str", doc='"cosim" (coupled run) or "traffic" (traffic-only run)'),
    Attr("name", "str", doc="run.name"),
    Attr("seed", "int", doc="run.seed (every random stream derives from it)"),
    Attr("dt", "float", "s", "structural time step run.dt"),
    Attr("traffic_step", "float", "s", "traffic step traffic.step"),
    Attr("warmup", "float", "s", "traffic warm-up run.warmup before t = 0"),
    Attr("duration", "float", "s", "recorded duration run.duration"),
    Attr("traffic_source", "str", doc='"sumo", "ca", "listed" or "site"'),
    Attr("sumo_version", "str", doc="version of SUMO", when=_SUMO),
    Attr("sumo_seed", "int", doc="seed given to SUMO (derived from run.seed)", when=_SUMO),
    Attr("n_modes", "int", doc="number of modes of the bridge", when='kind = "cosim"'),
    Attr("roughness_phi0", "float", "m^3/cycle",
         "roughness coefficient phi(n0) of the road PSD (report Eq. 5, values Eq. 6-7); 0 for a smooth road",
         when='kind = "cosim"'),
    Attr("roughness_label", "str", doc='how phi(n0) was given: a class ("good", ...), a number, an IRI or an age; '
                                       '"none" for a smooth road', when='kind = "cosim"'),
    Attr("realtime_factor", "float", "-", "simulated time / wall time of the run, from the start of `cosim run` "
         "(set-up included) to the end of the loop (a resumed run: the simulated time after the checkpoint over the "
         "resuming process's wall time, its SUMO replay included)", when='kind = "cosim", complete'),
    Attr("us_per_step_traffic", "float", "us", "wall time per structural step: traffic source",
         when='kind = "cosim", complete'),
    Attr("us_per_step_contact", "float", "us", "wall time per structural step: vehicle kinematics",
         when='kind = "cosim", complete'),
    Attr("us_per_step_solve", "float", "us", "wall time per structural step: coupled Newmark solve",
         when='kind = "cosim", complete'),
    Attr("us_per_step_recorders", "float", "us", "wall time per structural step: recorders",
         when='kind = "cosim", complete'),
    Attr("vehicles_entered", "int", doc="vehicles that entered the coupled system", when='kind = "cosim", complete'),
    Attr("vehicles_left", "int", doc="vehicles that left the coupled system", when='kind = "cosim", complete'),
    Attr("max_damage_per_hour", "float", "1/h", "largest hourly fatigue damage factor gamma_0 over the deck "
         "(NaN without deck outputs)", when='kind = "cosim", complete'),
    Attr("extreme_emtl", "float", "N", "most negative EMTL over the deck (NaN without deck outputs)",
         when='kind = "cosim", complete'),
    Attr("us_per_step_correction", "float", "us", "wall time per structural step: static correction (part of "
         "the recorders)", when='kind = "cosim", complete, static_correction'),
    Attr("steps_with_load", "int", doc="structural steps with at least one wheel on the deck",
         when='kind = "cosim", complete'),
    Attr("tyre_force_min", "float", "N", "smallest vertical tyre force of any wheel at any structural step (0 when "
         "a wheel lifted off: tyres transmit compression only)", when='kind = "cosim", complete'),
    Attr("liftoffs", "int", doc="wheel lift-off events of all vehicles", when='kind = "cosim", complete'),
    Attr("air_fraction", "float", "-", "fraction of wheel time in the air, all vehicles", when='kind = "cosim", complete'),
    Attr("contact_states", "int", doc="vehicle contact states with lifted wheels built during the run (condensed "
         "Newmark matrices per type and set of lifted contacts)", when='kind = "cosim", complete'),
    Attr("contact_iterations", "int", doc="extra active-set iterations of the structural steps (lift-offs and "
         "landings)", when='kind = "cosim", complete'),
    Attr("contact_unsettled", "int", doc="structural steps whose active set did not settle within the iteration "
         "limit (their last solution was kept)", when='kind = "cosim", complete'),
    Attr("warnings", "str", doc="what a user must know about the run (one per line), e.g. that no vehicle was on "
                                "the bridge during the recorded time", when="a warning was raised"),
))

BRIDGE = Group("bridge", "The modal model of the bridge and its deck mesh.", attrs=(
    Attr("kind", "str", doc='"plate" (deck of plate elements) or "beam" (two node rows)'),
    Attr("source", "str", doc="where the modes came from (solved model or modal file)"),
    Attr("n_modes", "int", doc="number of modes m"),
    Attr("support_x", "float[]", "m", "x of the support lines, deck coordinates"),
    Attr("girder_y", "float[]", "m", "y of the girder lines, deck coordinates (beam: the centre line)"),
    Attr("stress_computed", "bool", doc="the modes carry deck stresses (false: a beam without "
                                        "bridge.section_modulus, or a modal file without /stress and deck material; "
                                        "every stored stress is then 0 Pa, not a result)"),
    Attr("static_correction", "bool", doc="deck outputs include the quasi-static response of the truncated modes "
                                          "to the wheel forces (bridge.static_correction; docs/local_stress.md)",
         when='kind = "cosim"'),
    Attr("static_correction_note", "str", doc="why the correction is off although asked for (a modal-file bridge "
                                              "has no stiffness matrix)", when="static_correction asked, not possible"),
    Attr("correction_radius", "float", "m", "cut-off radius of the deck-wide residual (the envelopes)",
         when="static_correction"),
    Attr("correction_rank", "int", doc="residual modes of the deck-wide far field beyond the radius "
                                       "(bridge.correction_rank; 0: cut off)", when="static_correction, correction_rank > 0"),
    Attr("correction_tile", "float", "m", "tile side of the block low-rank deck-wide residual "
         "(bridge.correction_tile; replaces the radius)", when="static_correction, correction_tile > 0"),
    Attr("correction_tile_rank", "int", doc="basis vectors of the far field per tile (bridge.correction_tile_rank)",
         when="static_correction, correction_tile > 0"),
    Attr("correction_histories", "str", doc='"exact (no cut-off)": the stored histories get the full residual',
         when="static_correction"),
    Attr("correction_cutoff_error_displacement", "float", "-", "measured largest error of the cut-off residual "
         "(displacements), relative to the peak", when="static_correction, finite radius, output.deck"),
    Attr("correction_cutoff_error_stress", "float", "-", "measured largest error of the cut-off residual "
         "(stresses), relative to the peak", when="static_correction, finite radius, output.deck"),
))
BRIDGE_DECK = Group("bridge/deck", "The deck mesh in the report's numbering.")
MODAL = Group("modal", "Modal coordinates.")
NODES = Group("nodes", "Histories at the selected deck nodes (output.nodes).")
POINTS = Group("points", "Histories at arbitrary deck points (output.points).")
ELEMENTS = Group("elements", "Stress histories at the selected deck elements (output.elements).")
VEHICLES = Group("vehicles", "Tyre forces of the selected vehicles.")
ROAD = Group("road", "The road surface the tyres ran on.", attrs=(
    Attr("profile", "str", doc='"generated" (a random class, report Eq. 4-5) or the measured profile file name'),
    Attr("phi0", "float", "m^3/cycle", "roughness coefficient phi(n0) (Eq. 5; NaN for a measured profile)"),
    Attr("label", "str", doc="how the roughness was given"),
    Attr("iri_left", "float", "m/km", "IRI of the left wheel track over the path (Golden Car, ASTM E1926)"),
    Attr("iri_right", "float", "m/km", "IRI of the right wheel track over the path (Golden Car, ASTM E1926)"),
    Attr("iri_implied", "float", "m/km", "the IRI that Eq. 6a (Shiyab 2007) assigns to phi0 (NaN for a measured "
         "profile)"),
    Attr("footprint", "str", doc='road.footprint: "auto", a length [m] or 0 (point contact)'),
    Attr("footprint_lengths", "float[]", "m", "the distinct tyre contact lengths the run used (0: point contact)"),
), when="a rough road")
WHEEL_LOADS = Group("wheel_loads", "Dynamic wheel loads of every vehicle over every structural step of the recorded "
                    "run (a row per vehicle, written when it leaves or at the end), and per vehicle class.")
EMTL = Group("emtl", "Equivalent moving traffic load histories.", when=_DECK)
ENVELOPES = Group("envelopes", "Extremes of every deck node and element over every structural step.", when=_DECK)
FATIGUE = Group("fatigue", "Matsui punching-shear fatigue per deck node (report Eq. 13-20).", when=_DECK, attrs=(
    Attr("P_f0", "float", "N", "fatigue punching-shear strength P_f0 (report Eq. 13)"),
    Attr("V_ps", "float", "N", "static punching-shear strength V_ps (report Eq. 13)"),
    Attr("C1", "float", "-", "S-N constant C1 (report Eq. 14-16)"),
    Attr("C2", "float", "-", "S-N constant C2 (report Eq. 14-16)"),
    Attr("t0", "float", "s", "recorded duration the damage is counted over (report Eq. 18)"),
    Attr("strength", "str", doc='strength preset: "consistent" or "report"'),
    Attr("counting", "str", doc='cycle counting of damage_per_hour: "rainflow" or "passage"'),
    Attr("P0", "float", "N", "reference load of the equivalent cycles (report Eq. 17)"),
))
TRAFFIC = Group("traffic", "The traffic at every traffic step after the warm-up.", kinds=BOTH, attrs=(
    Attr("measured_mean_speed", "float", "m/s",
         "space-mean speed over the recorded steps (NaN: no vehicle on the path)"),
    Attr("measured_density", "float", "veh/km/lane", "mean number of vehicles on the path per km and lane"),
    Attr("measured_flow", "float", "veh/h/lane", "crossings of the bridge start per hour and lane"),
    Attr("min_vehicles_on_path", "float", "-", "fewest vehicles on the path at a step"),
    Attr("max_vehicles_on_path", "float", "-", "most vehicles on the path at a step"),
    Attr("lanes", "int", doc="number of lanes"),
    Attr("periodic", "bool", doc="ring road (vehicles leaving the exit re-enter the approach)"),
    Attr("approach", "float", "m", "length of the approach road"),
    Attr("bridge", "float", "m", "length of the bridge"),
    Attr("exit", "float", "m", "length of the exit road"),
    Attr("lane_width", "float", "m", "lane width"),
    Attr("classes", "str[]", doc="vehicle class names (columns of on_bridge; class codes of the source)"),
    Attr("class_lengths", "float[]", "m", "length of every class"),
    Attr("crossings_per_lane", "int[]", doc="crossings of the bridge start in every lane"),
    Attr("teleports", "int", doc="vehicles SUMO teleported", when=f'kind = "traffic", {_SUMO}'),
    Attr("collisions", "int", doc="collisions SUMO reported", when=f'kind = "traffic", {_SUMO}'),
    Attr("site_start", "float", "s", "time of day of t = 0 at the bridge (traffic.site.start)", when=_SITE),
    Attr("site_trucks", "str", doc='heavy vehicles: "bootstrap" or "replay" of the WIM records', when=_SITE),
    Attr("fit_geh_share_below_5", "float", "-", "share of the lane x class x interval counts with GEH < 5",
         when=f"{_SITE}, complete"),
    Attr("fit_total_flow", "float", "-", "(simulated - counted) / counted vehicles at the bridge entrance",
         when=f"{_SITE}, complete"),
    Attr("fit_speed_mean_rel_max", "float", "-", "largest |simulated - site| / site speed mean of a lane and class",
         when=f"{_SITE}, complete"),
    Attr("fit_speed_mean_rel_max_30", "float", "-", "the same over the lanes and classes with 30 or more "
         "simulated vehicles", when=f"{_SITE}, complete"),
    Attr("fit_gross_weight_ks", "float", "-", "KS distance of the heavy vehicles' gross weights from the WIM "
         "records'", when=f"{_SITE}, complete"),
    Attr("fit_n_heavy", "int", doc="heavy vehicles (WIM records) that crossed the bridge entrance",
         when=f"{_SITE}, complete"),
))

GROUPS: tuple[Group, ...] = (ROOT, BRIDGE, BRIDGE_DECK, MODAL, NODES, POINTS, ELEMENTS, VEHICLES, ROAD, WHEEL_LOADS, EMTL,
                             ENVELOPES, FATIGUE, TRAFFIC)
"""Every group of the results file, in the order of :data:`DATASETS`."""

# ----------------------------------------------------------------------------------------------
# datasets
# ----------------------------------------------------------------------------------------------

_COMPONENTS = Attr("components", "str[]", doc="names of the last axis", value=DISPLACEMENT_COMPONENTS)
_STRESS_AXES = "element, surface (top, bottom), component (sigma_xx, sigma_yy, tau_xy)"
_ENV_STRESS_AXES = Attr("axes", "str", doc="meaning of the axes", value=_STRESS_AXES)
_DISP_UNITS = ", ".join(DISPLACEMENT_UNITS)

FREQUENCIES = Dataset("bridge/frequencies", "Hz", ("m",), ("mode",), "f8", "natural frequencies, ascending")
DAMPING = Dataset("bridge/damping", "-", ("m",), ("mode",), "f8", "modal damping ratios")
PARTICIPATION = Dataset("bridge/participation", "kg^0.5, kg^0.5 m (Ux Uy Uz Rx Ry Rz)", ("m", "6"),
                        ("mode", "direction (Ux, Uy, Uz, Rx, Ry, Rz)"), "f8",
                        "participation factors Gamma = phi^T M r of the mass-normalised modes (rotations about "
                        "the global origin; NaN when unknown)")
MODE_KIND = Dataset("bridge/mode_kind", "-", ("m",), ("mode",), "S16",
                    "kind of every mode: longitudinal, lateral, vertical, torsional or transverse")
NODE_IDS = Dataset("bridge/deck/node_ids", "-", ("N",), ("node",), "i8",
                   "deck node ids (report numbering: (row - 1) nx + column)")
NODE_XYZ = Dataset("bridge/deck/node_xyz", "m", ("N", "3"), ("node", "coordinate (x, y, z)"), "f8",
                   "deck node coordinates: x along the bridge, y across, z up")
ELEMENT_IDS = Dataset("bridge/deck/element_ids", "-", ("E",), ("element",), "i8",
                      "deck element ids (report numbering: (strip - 1) (nx - 1) + bay)")
ELEMENT_NODES = Dataset("bridge/deck/element_nodes", "-", ("E", "4"), ("element", "corner"), "i8",
                        "node ids of every element, counter-clockwise from (-x, -y)")
GRID_X = Dataset("bridge/deck/grid_x", "m", ("nx",), ("column",), "f8", "x of the node columns, increasing")
GRID_Y = Dataset("bridge/deck/grid_y", "m", ("ny",), ("row",), "f8", "y of the node rows, increasing")

TIME = Dataset("time", "s", ("nt",), ("time",), "f8", "output times (output.rate), 0 at the end of the warm-up",
               clock="output")
MODAL_Q = Dataset("modal/q", "kg^0.5 m (mass-normalised modal coordinate)", ("nt", "m"), ("time", "mode"), "f8",
                  "modal coordinates of the mass-normalised modes", clock="output")
HISTORY_NODE_IDS = Dataset("nodes/ids", "-", ("n",), ("node",), "i8",
                           "ids of the nodes with histories (output.nodes, default: the representative nodes)")
NODE_DISPLACEMENT = Dataset("nodes/displacement", _DISP_UNITS, ("nt", "n", "3"), ("time", "node", "component"),
                            "f8", "vertical (uz) [m], lateral (uy) [m] and torsional (rotation about x) [rad] "
                            "displacement", attrs=(_COMPONENTS,), clock="output")
POINT_XY = Dataset("points/xy", "m", ("p", "2"), ("point", "coordinate (x, y)"), "f8",
                   "deck points with histories (output.points)")
POINT_DISPLACEMENT = Dataset("points/displacement", _DISP_UNITS, ("nt", "p", "3"), ("time", "point", "component"),
                             "f8", "displacement at the points (plate shape functions), components as "
                             "/nodes/displacement", attrs=(_COMPONENTS,), clock="output")
HISTORY_ELEMENT_IDS = Dataset("elements/ids", "-", ("e",), ("element",), "i8",
                              "ids of the elements with stress histories (output.elements)")
ELEMENT_STRESS = Dataset("elements/stress", "Pa", ("nt", "e", "2", "3"), ("time", "element", "surface", "component"),
                         "f8", "stresses at the element centres, top and bottom surface x (sigma_xx, sigma_yy, "
                         "tau_xy), membrane plus bending",
                         attrs=(Attr("axes", "str", doc="meaning of the axes", value="time, " + _STRESS_AXES),),
                         clock="output")
def _hist_disp(which: str, time: bool) -> Dataset:
    return Dataset(f"nodes/displacement_{which}{'_time' if time else ''}", "s" if time else _DISP_UNITS,
                   ("n", "3"), ("node", "component"), "f8",
                   (f"time of the {which}imum" if time else f"{which}imum") + " displacement of the nodes with "
                   "histories over every structural step (not only the output samples), exact: the modes plus, "
                   "with the static correction, the full residual of the truncated modes (no cut-off); written "
                   "at the end", attrs=(_COMPONENTS,), when="complete")


def _hist_stress(which: str, time: bool) -> Dataset:
    return Dataset(f"elements/stress_{which}{'_time' if time else ''}", "s" if time else "Pa",
                   ("e", "2", "3"), ("element", "surface", "component"), "f8",
                   (f"time of the {which}imum" if time else f"{which}imum") + " stress of the elements with "
                   "histories over every structural step, exact as /nodes/displacement_min; written at the end",
                   attrs=(Attr("axes", "str", doc="meaning of the axes", value=_STRESS_AXES),), when="complete")


HIST_DISP_MIN, HIST_DISP_MAX = _hist_disp("min", False), _hist_disp("max", False)
HIST_DISP_MIN_TIME, HIST_DISP_MAX_TIME = _hist_disp("min", True), _hist_disp("max", True)
HIST_STRESS_MIN, HIST_STRESS_MAX = _hist_stress("min", False), _hist_stress("max", False)
HIST_STRESS_MIN_TIME, HIST_STRESS_MAX_TIME = _hist_stress("min", True), _hist_stress("max", True)
HISTORY_EXTREMES = (HIST_DISP_MIN, HIST_DISP_MAX, HIST_DISP_MIN_TIME, HIST_DISP_MAX_TIME,
                    HIST_STRESS_MIN, HIST_STRESS_MAX, HIST_STRESS_MIN_TIME, HIST_STRESS_MAX_TIME)
"""The exact per-step extremes of the selected nodes and elements (:class:`cosim.response.recorders.ResponseRecorder`)."""

VEHICLE_IDS = Dataset("vehicles/ids", "-", ("v",), ("vehicle",), "i8",
                      "ids of the vehicles with tyre forces (every listed vehicle, else the first of each class on "
                      "the road at t = 0; on an open road, of a class with none there, the first to enter; -1 while "
                      "none of its class has come)")
CONTACT_FORCE = Dataset("vehicles/contact_force", "N", ("nt", "v", "w"), ("time", "vehicle", "wheel"), "f8",
                        "vertical tyre force per wheel (w: most wheels of a stored vehicle), + downward; NaN while "
                        "the vehicle is not on the path and for the wheels a vehicle does not have",
                        attrs=(Attr("description", "str",
                                    value="vertical tyre force on the road per wheel, + downward; "
                                          "NaN when the vehicle is not on the path"),),
                        clock="output")
_WL = "wheel_loads/"
WL_IDS = Dataset(_WL + "ids", "-", ("nwv",), ("vehicle",), "i8", "vehicle id (traffic source)")
WL_TYPE = Dataset(_WL + "type", "-", ("nwv",), ("vehicle",), "S32", "vehicle type: library class name, or "
                  "listed.<i> for a listed vehicle")
WL_STEPS = Dataset(_WL + "steps", "-", ("nwv",), ("vehicle",), "i8", "structural steps the vehicle was on the road")
WL_STATIC = Dataset(_WL + "static", "N", ("nwv", "w"), ("vehicle", "wheel"), "f8", "static wheel load G (NaN: no "
                    "such wheel)")
WL_DLC = Dataset(_WL + "dlc", "-", ("nwv", "w"), ("vehicle", "wheel"), "f8", "dynamic load coefficient: standard "
                 "deviation of the tyre force / static wheel load")
WL_PEAK = Dataset(_WL + "peak_factor", "-", ("nwv", "w"), ("vehicle", "wheel"), "f8", "largest tyre force / static "
                  "wheel load (peak dynamic amplification)")
WL_AIR = Dataset(_WL + "air_fraction", "-", ("nwv", "w"), ("vehicle", "wheel"), "f8", "fraction of the steps the "
                 "wheel was in the air")
WL_LIFTOFFS = Dataset(_WL + "liftoffs", "-", ("nwv", "w"), ("vehicle", "wheel"), "i8", "lift-off events")
WL_MIN = Dataset(_WL + "min_factor", "-", ("nwv", "w"), ("vehicle", "wheel"), "f8", "smallest tyre force / static "
                 "wheel load (0: the wheel lifted)")
WL_CLASSES = Dataset(_WL + "classes", "-", ("ncl",), ("class",), "S32", "vehicle classes (model names) of the "
                     "class rows")
WL_CLASS_DLC = Dataset(_WL + "class_dlc", "-", ("ncl",), ("class",), "f8", "pooled DLC of the class: root of the "
                       "sample-weighted mean of its wheels' DLC^2 (NaN: the class did not run)")
WL_CLASS_PEAK = Dataset(_WL + "class_peak_factor", "-", ("ncl",), ("class",), "f8", "largest tyre force / static "
                        "load of any wheel of the class")
WL_CLASS_AIR = Dataset(_WL + "class_air_fraction", "-", ("ncl",), ("class",), "f8", "fraction of the class's wheel "
                       "time in the air")
WL_CLASS_LIFTOFFS = Dataset(_WL + "class_liftoffs", "-", ("ncl",), ("class",), "i8", "lift-off events of the "
                            "class's wheels")
WL_CLASS_VEHICLES = Dataset(_WL + "class_vehicles", "-", ("ncl",), ("class",), "i8", "vehicles of the class")
EMTL_NODES = Dataset("emtl/nodes", "N", ("nt", "n"), ("time", "node"), "f8",
                     "equivalent moving traffic load at /nodes/ids, negative downward",
                     attrs=(Attr("description", "str", value="equivalent moving traffic load at /nodes/ids, "
                                                            "negative downward"),),
                     clock="output", when=_DECK)


def _env_disp(which: str, time: bool) -> Dataset:
    return Dataset(f"envelopes/displacement_{which}{'_time' if time else ''}", "s" if time else _DISP_UNITS,
                   ("N", "3"), ("node", "component"), "f8",
                   (f"time of the {which}imum" if time else f"{which}imum") + " displacement of every deck node "
                   "over every structural step", attrs=(_COMPONENTS,), when=_DECK)


def _env_stress(which: str, time: bool) -> Dataset:
    return Dataset(f"envelopes/stress_{which}{'_time' if time else ''}", "s" if time else "Pa",
                   ("E", "2", "3"), ("element", "surface", "component"), "f8",
                   (f"time of the {which}imum" if time else f"{which}imum") + " stress of every deck element "
                   "over every structural step", attrs=(_ENV_STRESS_AXES,), when=_DECK)


DISPLACEMENT_MIN = _env_disp("min", False)
DISPLACEMENT_MAX = _env_disp("max", False)
DISPLACEMENT_MIN_TIME = _env_disp("min", True)
DISPLACEMENT_MAX_TIME = _env_disp("max", True)
STRESS_MIN = _env_stress("min", False)
STRESS_MAX = _env_stress("max", False)
STRESS_MIN_TIME = _env_stress("min", True)
STRESS_MAX_TIME = _env_stress("max", True)
EMTL_MIN = Dataset("envelopes/emtl_min", "N", ("N",), ("node",), "f8",
                   "most negative (downward) EMTL of every deck node (0 where it never loads downward)",
                   attrs=(Attr("description", "str", value="most negative (downward) EMTL"),), when=_DECK)
EMTL_MIN_TIME = Dataset("envelopes/emtl_min_time", "s", ("N",), ("node",), "f8", "time of emtl_min", when=_DECK)

DAMAGE_PER_HOUR = Dataset("fatigue/damage_per_hour", "1/h", ("N",), ("node",), "f8",
                          "hourly fatigue damage factor gamma_0 (report Eq. 18) with fatigue.counting",
                          attrs=(Attr("description", "str", value="hourly fatigue damage factor gamma_0 (Eq. 18), "
                                                                  "per deck node"),), when=_DECK)
LIFE_YEARS = Dataset("fatigue/life_years", "years", ("N",), ("node",), "f8",
                     "fatigue life N0 / N_eq,year (report Eq. 19-20); inf without damage", when=_DECK)
DAMAGE_PER_HOUR_PASSAGE = Dataset("fatigue/damage_per_hour_passage", "1/h", ("N",), ("node",), "f8",
                                  "gamma_0 with passage counting (one cycle per wheel passage)", when=_DECK)
DAMAGE_PER_HOUR_RAINFLOW = Dataset("fatigue/damage_per_hour_rainflow", "1/h", ("N",), ("node",), "f8",
                                   "gamma_0 with rainflow counting (ASTM E1049-85)", when=_DECK)

TRAFFIC_TIME = Dataset("traffic/time", "s", ("ntt",), ("time",), "f8", "traffic step times, 0 at the end of the "
                       "warm-up", clock="traffic", kinds=BOTH)
ON_BRIDGE = Dataset("traffic/on_bridge", "-", ("ntt", "nc"), ("time", "class"), "i4",
                    "vehicles of each class with any part on the bridge",
                    attrs=(Attr("classes", "str[]", doc="class of every column"),), clock="traffic", kinds=BOTH)
BRIDGE_MASS = Dataset("traffic/bridge_mass", "kg", ("ntt",), ("time",), "f8",
                      "gross mass of the vehicles on the bridge", clock="traffic", kinds=BOTH)
TRAJECTORIES = _table("traffic/trajectories", "nrow", (
    Column("time", "f8", "s", "time of the traffic step"),
    Column("vehicle", "i8", "-", "vehicle id"),
    Column("x", "f8", "m", "path position of the front bumper from the bridge start"),
    Column("y", "f8", "m", "lateral position, deck coordinates"),
    Column("lane", "i2", "-", "lane (0 = rightmost)"),
    Column("speed", "f8", "m/s", "speed"),
), "one row per vehicle and traffic step", clock="traffic", kinds=BOTH, when="output.trajectories = true")
VEHICLE_TABLE = _table("traffic/vehicles", "nveh", (
    Column("id", "i8", "-", "vehicle id"),
    Column("class", "S16", "-", "vehicle class"),
    Column("source_id", "S32", "-", "the traffic source's own id"),
    Column("mass", "f8", "kg", "gross mass (a listed vehicle: its own model's, a moving force weight / g)"),
    Column("t_enter", "f8", "s", "first time on the path"),
    Column("t_exit", "f8", "s", "last time on the path; NaN if still on it at the end or on a ring"),
), "every vehicle seen, written at the end of the run", kinds=BOTH, when="complete")

FIT_COLUMNS: tuple[Column, ...] = (
    Column("metric", "S24", "-", "measure: count_hourly, geh_share_below_5, total_flow, speed_mean, speed_sd, "
                                 "speed_ks, gross_weight_ks, axle_count_share, axle_count_ks, lane_share, wim_skipped"),
    Column("lane", "i2", "-", "lane (0 = rightmost); -1 = all lanes"),
    Column("cls", "S24", "-", 'vehicle class ("" = all); the axle count for axle_count_share'),
    Column("interval", "i4", "-", "count interval index, -1 = all"),
    Column("t_start", "f8", "s", "interval start, time of day"),
    Column("t_end", "f8", "s", "interval end, time of day"),
    Column("site", "f8", "see metric", "site value: hourly flow [veh/h], speed [m/s], weight [N] or share [-]"),
    Column("sim", "f8", "see metric", "simulated value, same unit"),
    Column("statistic", "f8", "see metric", "GEH, KS distance D, difference sim - site, share or relative difference"),
    Column("n_site", "i8", "-", "site sample size (vehicles); -1 = none"),
    Column("n_sim", "i8", "-", "simulated sample size (vehicles); -1 = none"),
)
"""Columns of ``/traffic/fit``: :data:`cosim.site.fit.FIT_DTYPE` (a test keeps the two equal)."""

TRAFFIC_FIT = _table("traffic/fit", "nfit", FIT_COLUMNS,
                     "the fit of the simulated traffic to the site data over the recorded time (cosim.site.fit; "
                     "docs/site_data.md): GEH of the counts per lane x class x interval, speeds, heavy-vehicle "
                     "weights and axles against the WIM records, lane shares; written at the end",
                     kinds=BOTH, when=f"{_SITE}, complete")
DETECTIONS = _table("traffic/detections", "ndet", (
    Column("time", "f8", "s", "crossing time of the bridge entrance, 0 at the end of the warm-up"),
    Column("lane", "i2", "-", "lane (0 = rightmost)"),
    Column("vehicle", "i8", "-", "vehicle id"),
    Column("class", "S16", "-", "vehicle class"),
    Column("speed", "f8", "m/s", "speed at the crossing"),
    Column("gross_weight", "f8", "N", "gross weight (the WIM record's; the library model's weight otherwise)"),
    Column("axles", "i2", "-", "number of axles"),
    Column("wim", "i1", "-", "1: the vehicle is a WIM record with its own dynamic model"),
), "every vehicle the virtual detector (one SUMO induction loop per lane) saw cross the bridge entrance during "
   "the recorded time; written at the end", kinds=BOTH, when=f"{_SITE}, complete")
SITE_WIM = _table("traffic/site_wim", "nwim", (
    Column("time_of_day", "f8", "s", "passage time at the WIM site, time of day"),
    Column("lane", "i2", "-", "lane (0 = rightmost)"),
    Column("speed", "f8", "m/s", "speed"),
    Column("gross_weight", "f8", "N", "gross weight"),
    Column("axles", "i2", "-", "number of axles"),
    Column("fhwa_class", "i2", "-", "FHWA class (from the axles when the file gave none)"),
), "the WIM records the heavy vehicles are compared with (bootstrap: every record of the WIM classes; replay: "
   "those of the recorded time); written at the end", kinds=BOTH, when=f"{_SITE}, complete")

DATASETS: tuple[Dataset, ...] = (
    FREQUENCIES, DAMPING, PARTICIPATION, MODE_KIND, NODE_IDS, NODE_XYZ, ELEMENT_IDS, ELEMENT_NODES, GRID_X, GRID_Y,
    TIME, MODAL_Q, HISTORY_NODE_IDS, NODE_DISPLACEMENT, POINT_XY, POINT_DISPLACEMENT, HISTORY_ELEMENT_IDS,
    ELEMENT_STRESS, *HISTORY_EXTREMES, VEHICLE_IDS, CONTACT_FORCE,
    WL_IDS, WL_TYPE, WL_STEPS, WL_STATIC, WL_DLC, WL_PEAK, WL_MIN, WL_AIR, WL_LIFTOFFS,
    WL_CLASSES, WL_CLASS_DLC, WL_CLASS_PEAK, WL_CLASS_AIR, WL_CLASS_LIFTOFFS, WL_CLASS_VEHICLES, EMTL_NODES,
    DISPLACEMENT_MIN, DISPLACEMENT_MAX, DISPLACEMENT_MIN_TIME, DISPLACEMENT_MAX_TIME,
    STRESS_MIN, STRESS_MAX, STRESS_MIN_TIME, STRESS_MAX_TIME, EMTL_MIN, EMTL_MIN_TIME,
    DAMAGE_PER_HOUR, LIFE_YEARS, DAMAGE_PER_HOUR_PASSAGE, DAMAGE_PER_HOUR_RAINFLOW,
    TRAFFIC_TIME, ON_BRIDGE, BRIDGE_MASS, TRAJECTORIES, VEHICLE_TABLE, TRAFFIC_FIT, DETECTIONS, SITE_WIM,
)
"""Every dataset of the results file."""

BY_PATH: dict[str, Dataset] = {d.path: d for d in DATASETS}
"""Datasets by path."""

GROUP_BY_PATH: dict[str, Group] = {g.path: g for g in GROUPS}
"""Groups by path (``"/"`` for the root)."""

ENVELOPES_BY_NAME: dict[str, Dataset] = {d.name: d for d in DATASETS if d.group == "envelopes"}
"""The ``/envelopes`` datasets by name (``"displacement_min"``, ``"emtl_min_time"``, ...)."""

HISTORIES: tuple[Dataset, ...] = tuple(d for d in DATASETS if d.clock == "output")
"""The datasets that grow with ``/time`` (a partial file is read to their common length)."""

ENVELOPE_PAIRS: tuple[tuple[str, Dataset, Dataset], ...] = (
    ("min", DISPLACEMENT_MIN, STRESS_MIN), ("max", DISPLACEMENT_MAX, STRESS_MAX),
    ("min_time", DISPLACEMENT_MIN_TIME, STRESS_MIN_TIME), ("max_time", DISPLACEMENT_MAX_TIME, STRESS_MAX_TIME),
)
"""(which, node displacement envelope, element stress envelope) in the order they are written."""


def damage_per_hour_of(counting: str) -> Dataset:
    """The ``/fatigue/damage_per_hour_<counting>`` dataset of a cycle counting (:data:`COUNTINGS`)."""
    return BY_PATH[f"fatigue/damage_per_hour_{counting}"]


def group_of(path: str) -> Group | None:
    """The declared group at ``path`` (``"/"`` or ``""`` for the root), or None."""
    return GROUP_BY_PATH.get("/" if path in ("", "/") else path.strip("/"))


# ----------------------------------------------------------------------------------------------
# the user document
# ----------------------------------------------------------------------------------------------

def _md_attrs(attrs: tuple[Attr, ...]) -> list[str]:
    rows = ["| attribute | type | units | when | what |", "|---|---|---|---|---|"]
    for a in attrs:
        what = a.doc + (f" (value: `{', '.join(a.value) if isinstance(a.value, tuple) else a.value}`)"
                        if a.value is not None else "")
        rows.append(f"| `{a.name}` | {a.type} | {a.units} | {a.when or 'always'} | {what} |")
    return rows


_INTRO = """\
# The results file (HDF5, format version 1)

<!-- generated from cosim/io/layout.py by `python -m cosim.io.layout > docs/results_file.md`;
tests/test_layout.py keeps the two equal -->

`cosim run` and `cosim traffic` write one HDF5 file per run (root attribute `kind`: `cosim` or `traffic`).
Read it with h5py or with `cosim.io.reader.Results`; `cosim.io.summary` condenses it (extremes, fatigue, a
JSON-ready summary).

## Conventions

* SI units. Every dataset has a `units` attribute; a compound table has one JSON object mapping column to
  unit. `-` marks a dimensionless number, an id, a count or text.
* Time t = 0 is the end of the traffic warm-up. Its sample is the static start: the bridge and the vehicles then on
  the road in their coupled static equilibrium (tyre forces, EMTL and responses of the static wheel loads).
* Shapes: `m` modes, `N` deck nodes, `E` deck elements, `nx` x `ny` the deck grid; `n`, `e`, `p`, `v` the
  nodes, elements, points and vehicles with histories, `w` wheels; `nt` output samples (`output.rate`), `ntt`
  traffic steps, `nc` vehicle classes, `nveh` vehicles seen, `nrow` trajectory rows.
* Deck coordinates: x along the bridge from its start, y across, z up. Node and element ids are the report's
  numbering.

## Complete and partial files

A run writes `NAME.partial.h5` next to the target with the root attribute `complete = false`, and renames it
to `NAME.h5` with `complete = true` only after a clean finish. A run that fails keeps the partial file,
`complete = false`, with the error in the root attribute `error`, so what was computed is never lost and never
mistaken for a finished run. The growing datasets (clock `output` or `traffic` below) of a partial file may
have been flushed to different lengths: `Results` reads the output-clock histories to their common length.
What is written at the end of a run (envelopes, fatigue, the vehicles table, the `/traffic` attributes, the
timing attributes of the root) is missing from a failed run's file.

## Groups and attributes

"""
"""The text of ``docs/results_file.md`` before the tables."""


def markdown() -> str:
    """``docs/results_file.md``: the contract for users, generated from this module."""
    out = _INTRO.splitlines()
    for g in GROUPS:
        kinds = ", ".join(g.kinds)
        out.append(f"### `{'/' if g.path == '/' else '/' + g.path}`")
        out.append("")
        out.append(f"{g.doc} Files: {kinds}." + (f" Present when {g.when}." if g.when else ""))
        out.append("")
        if g.attrs:
            out += _md_attrs(g.attrs)
            out.append("")
    out += ["## Datasets", "",
            "| path | shape | dtype | units | axes | clock | files | when | what |",
            "|---|---|---|---|---|---|---|---|---|"]
    for d in DATASETS:
        units = "JSON per column" if d.columns else d.units
        out.append(f"| `/{d.path}` | ({', '.join(d.shape)}) | {d.dtype} | {units} | {', '.join(d.axes)} | "
                   f"{d.clock or 'once'} | {', '.join(d.kinds)} | {d.when or 'always'} | {d.doc} |")
    out.append("")
    attrs = [d for d in DATASETS if d.attrs]
    out += ["### Dataset attributes besides `units`", "",
            "| dataset | attribute | type | value or meaning |", "|---|---|---|---|"]
    for d in attrs:
        for a in d.attrs:
            val = (", ".join(a.value) if isinstance(a.value, tuple) else a.value) if a.value is not None else a.doc
            out.append(f"| `/{d.path}` | `{a.name}` | {a.type} | {val} |")
    out.append("")
    for d in DATASETS:
        if d.columns:
            out += [f"### Table `/{d.path}`", "", f"{d.doc[0].upper() + d.doc[1:]}.", "",
                    "| column | dtype | units | what |", "|---|---|---|---|"]
            out += [f"| `{c.name}` | {c.dtype} | {c.units} | {c.doc} |" for c in d.columns]
            out.append("")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover - regenerates docs/results_file.md
    print(markdown(), end="")
