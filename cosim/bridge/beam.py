"""Beam bridges: a continuous Euler-Bernoulli beam of frame elements along x (vertical bending only).

The deck is the beam line with a width: a two-row deck mesh at y = -width/2 and +width/2 whose
nodes both carry the beam node's motion, so w(x) is independent of y and v = rx = 0.
"""

from __future__ import annotations

import numpy as np

from cosim.bridge import fe
from cosim.bridge.deck import DeckMesh


def build(spans: tuple[float, ...], EI: float, mass_per_length: float, width: float,
          supports: tuple[str, ...] = (), elements_per_span: int = 20,
          section_modulus: float | None = None) -> fe.StructureModel:
    """Assemble a continuous beam.

    Parameters
    ----------
    spans
        Span lengths [m].
    EI
        Bending stiffness [N m^2].
    mass_per_length
        Mass per unit length [kg/m].
    width
        Deck width carried by the beam [m].
    supports
        ``"pinned"`` or ``"fixed"`` per support line (len(spans) + 1); default all pinned.
    elements_per_span
        Frame elements per span.
    section_modulus
        For deck stress [m^3] (None: stress zero).

    Returns
    -------
    StructureModel with kind ``"beam"``; only uz and ry are free.
    """
    supports = tuple(supports) or ("pinned",) * (len(spans) + 1)
    if len(supports) != len(spans) + 1:
        raise ValueError("supports needs one entry per support line")
    xs = [np.zeros(1)]
    cols = [0]
    x0 = 0.0
    for L in spans:
        xs.append(x0 + L * np.arange(1, elements_per_span + 1) / elements_per_span)
        x0 += L
        cols.append(cols[-1] + elements_per_span)
    x = np.concatenate(xs)
    n = x.size
    xyz = np.column_stack([x, np.zeros(n), np.zeros(n)])
    sec = fe.FrameSection(E=1.0, G=1.0, A=1.0, Iy=EI, Iz=EI, J=1.0, rho=mass_per_length, Ip=0.0)
    asm = fe.Assembler(n)
    Kg, Mg = fe.frame_global(sec, xyz[:-1], xyz[1:])
    asm.add(fe.element_dofs(np.column_stack([np.arange(n - 1), np.arange(1, n)])), Kg, Mg)
    K, M = asm.matrices()
    fixed = fe.restraint_mask(n, np.arange(n), [0, 1, 3, 5])
    cols = np.array(cols)
    fixed |= fe.restraint_mask(n, cols, [2])
    clamped = cols[np.array([s == "fixed" for s in supports])]
    fixed |= fe.restraint_mask(n, clamped, [4])
    model = fe.FEModel(K=K, M=M, xyz=xyz, free=~fixed)
    mesh = DeckMesh.structured(x, np.array([-width / 2.0, width / 2.0]))
    return fe.StructureModel(fe=model, mesh=mesh, deck_nodes=np.tile(np.arange(n), 2), kind="beam",
                             EI=EI, section_modulus=section_modulus)
