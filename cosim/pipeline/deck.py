"""The deck-wide outputs of a coupled run (``output.deck``): envelopes, EMTL and fatigue.

Over the loop: the minimum and maximum of every deck node and element at every structural step
(:class:`~cosim.response.envelope.DeckEnvelope`), the equivalent moving traffic load of the selected
nodes at the output rate (report section 2.5) and its Miner sums
(:class:`~cosim.loads.emtl.EMTLAccumulator`); at the end, the envelopes, the EMTL envelope and the
Matsui punching-shear fatigue of every deck node (report section 2.6, Eq. 18,
:func:`~cosim.fatigue.matsui.fatigue_from_sums`).
"""

from __future__ import annotations

import numpy as np

from cosim.core import state as _state
from cosim.fatigue.matsui import fatigue_from_sums
from cosim.io import layout as L
from cosim.loads.emtl import EMTLAccumulator
from cosim.response.envelope import DeckEnvelope
from cosim.scenario.model import FatigueConfig


class DeckOutputs:
    """Envelopes, EMTL histories and fatigue sums of a run, written at the end.

    Parameters
    ----------
    writer
        The results writer.
    modal
        The modal model.
    nodes
        Deck node ids whose EMTL history is stored.
    fatigue
        The ``[fatigue]`` table (EMTL gate and passage threshold, counting method, C1).
    dt
        Structural step [s].
    q0
        Modal coordinates at the start (static equilibrium) [kg^0.5 m].
    correction
        The static correction of the truncated modes (:class:`~cosim.response.correction.StaticCorrection`)
        or None: the envelopes of every node and element then include the residual under the wheels.
    contacts0
        ``(s, y, force)`` of the on-deck contacts at the start (for the correction of the first step).
    crossings
        Sample every node's EMTL also where a wheel crosses its grid column inside a step
        (``output.emtl_sampling = "crossings"``; :meth:`~cosim.loads.emtl.EMTLAccumulator.add_block`).
    """

    def __init__(self, writer, modal, nodes: np.ndarray, fatigue: FatigueConfig, dt: float, q0: np.ndarray,
                 correction=None, contacts0: tuple | None = None, crossings: bool = True) -> None:
        self.fatigue = fatigue
        self.dt = float(dt)
        self.crossings = bool(crossings)
        self.n_nodes = len(nodes)
        self.envelope = DeckEnvelope(modal, correction=correction)
        self.envelope.add(0.0, q0, contacts0)
        self.emtl = EMTLAccumulator(modal.mesh, selected=modal.mesh.node_index(nodes), C1=fatigue.C1,
                                    gate=fatigue.gate, passage_threshold=fatigue.passage_threshold, dt=dt)
        self.series = writer.series(L.EMTL_NODES, (len(nodes),))
        # the end-of-run arrays are created now and filled by write() (a streaming file only grows)
        n_nodes, n_elements = modal.mesh.node_ids.size, modal.mesh.element_ids.size
        for _which, disp_spec, stress_spec in L.ENVELOPE_PAIRS:
            writer.declare(disp_spec, (n_nodes, 3))
            writer.declare(stress_spec, (n_elements, 2, 3))
        for spec in (L.EMTL_MIN, L.EMTL_MIN_TIME, L.DAMAGE_PER_HOUR, L.LIFE_YEARS):
            writer.declare(spec, (n_nodes,))
        for counting in self.emtl.miner_sums():
            writer.declare(L.damage_per_hour_of(counting), (n_nodes,))
        # EMTL of the selected nodes at the last step; at the start, of the static wheel loads on the deck
        self._prev = np.zeros(len(nodes))
        if contacts0 is not None and len(contacts0[0]):
            s0, y0, P0 = (np.asarray(a, float) for a in contacts0)  # deck-plan x, y as emtl.wheel_loads
            self._prev = self.emtl.distribute(s0 + self.emtl._x0, y0 + self.emtl._y_mid, P0)[self.emtl.selected]

    def get_state(self) -> dict:
        """Plain-data state (:mod:`cosim.core.state`): the envelope's, the EMTL accumulator's and the EMTL
        of the selected nodes at the last step."""
        out = {"prev": self._prev.copy()}
        out.update(_state.nest("envelope", self.envelope.get_state()))
        out.update(_state.nest("emtl", self.emtl.get_state()))
        return out

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`."""
        self._prev = np.asarray(state["prev"]).copy()
        self.envelope.set_state(_state.part("envelope", state))
        self.emtl.set_state(_state.part("emtl", state))

    def sample_start(self) -> None:
        """The output sample at t = 0: the EMTL of the static wheel loads on the deck at the start (the
        counters and the EMTL envelope start with the first step)."""
        self.series.append(self._prev[None, :])

    def add_block(self, k0: int, times: np.ndarray, res, due: tuple[np.ndarray, np.ndarray, np.ndarray],
                  speed: np.ndarray | None = None) -> None:
        """Add a block of structural steps ``k0 ..``.

        Parameters
        ----------
        k0
            Number of the block's first step.
        times
            Times of the block's steps [s] (from the start of recording).
        res
            The integrator's :class:`~cosim.coupling.integrator.BlockResult`.
        due
            ``(j, k, alpha)`` of the output samples in the block
            (:meth:`~cosim.response.sampling.OutputSampler.due_block`): each sample's EMTL is the linear
            interpolation between steps ``k - 1`` and ``k`` with weight ``alpha`` on step ``k``.
        speed
            (nb, nv) speed of every vehicle slot at each step [m/s] (the block's kinematics), for the EMTL's
            crossing samples; None samples the EMTL at the steps only.
        """
        self.envelope.add_block(times, res.q, res)
        loads = np.empty((len(times) + 1, self.n_nodes))  # EMTL of the selected nodes; row 0: the step before
        loads[0] = self._prev
        vel = None
        if self.crossings and speed is not None:
            nb = len(times)
            steps = np.repeat(np.arange(nb), np.diff(res.offsets[: nb + 1]))
            vel = np.asarray(speed)[steps, np.asarray(res.deck_vehicle, np.intp)]
        loads[1:] = self.emtl.add_block(res, times, vel, self.dt)
        js, ks, al = due
        if len(js):
            r = ks - k0
            self.series.append((1.0 - al)[:, None] * loads[r] + al[:, None] * loads[r + 1])
        self._prev = loads[-1]

    def write(self, writer, duration: float, summary: dict) -> None:
        """Envelopes of every node and element, the EMTL envelope and the fatigue results.

        Sets ``summary["max_damage_per_hour"]`` (largest hourly damage factor gamma_0 of report Eq. 18)
        and ``summary["extreme_emtl"]`` [N] (most negative EMTL).

        Parameters
        ----------
        writer
            The results writer.
        duration
            Recorded duration [s] (the Miner sums become damage per hour over it).
        summary
            The run's summary, updated in place.
        """
        self.envelope.write(writer)
        emtl = self.emtl
        emtl_min = np.where(np.isfinite(emtl.emtl_min), emtl.emtl_min, 0.0)
        emtl_min = np.minimum(emtl_min, 0.0)
        writer.array(L.EMTL_MIN, emtl_min)
        writer.array(L.EMTL_MIN_TIME, emtl.emtl_min_time)
        fat = fatigue_from_sums(emtl.miner_sums(), duration, self.fatigue, P_ref=emtl.P_ref)
        main_fat = fat[self.fatigue.counting]
        writer.array(L.DAMAGE_PER_HOUR, main_fat.damage_per_hour)
        writer.array(L.LIFE_YEARS, main_fat.life_years)
        for name, res in fat.items():
            writer.array(L.damage_per_hour_of(name), res.damage_per_hour)
        writer.set_attrs(L.FATIGUE, **main_fat.attrs())
        summary["max_damage_per_hour"] = float(np.max(main_fat.damage_per_hour))
        summary["extreme_emtl"] = float(emtl_min.min())
