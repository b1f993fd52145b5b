"""A beam's deck stresses need ``bridge.section_modulus``: without it they are not computed, and the run, the
results file and the report say so instead of reporting 0 Pa as a result."""

from __future__ import annotations

import math

import h5py
import numpy as np
from conftest import force_on_beam_text

from cosim.cli.main import main
from cosim.io.reader import Results

P, SPAN, SPEED = 50.0e3, 25.0, 25.0  # the builder's moving force [N], span [m], speed [m/s]


def _run(tmp_path, name: str, extra: str) -> tuple[int, str]:
    text = force_on_beam_text(name, 1.4).replace("n_modes = 4\n", "n_modes = 4\n" + extra)
    text = text.replace("figures = false\n", "figures = false\nelements = [10]\n")
    toml = tmp_path / f"{name}.toml"
    toml.write_text(text)
    return main(["-q", "run", str(toml), "-o", str(tmp_path / f"{name}.h5")]), str(toml)


def test_a_beam_without_section_modulus_says_its_stresses_are_not_computed(tmp_path, capsys, caplog) -> None:
    rc, toml = _run(tmp_path, "nos", "")
    assert rc == 0
    assert "WARNING: the deck stresses are not computed" in capsys.readouterr().out
    with Results(tmp_path / "nos.h5") as r:
        assert r.stress_computed is False
        assert "bridge.section_modulus" in str(r.attrs["warnings"])
    html = (tmp_path / "nos_report.html").read_text()
    assert "Deck stresses not computed" in html and "Representative elements" not in html
    # validate says it before the run
    caplog.clear()
    with caplog.at_level("WARNING"):
        assert main(["validate", toml]) == 0
    assert any("bridge.section_modulus" in rec.message for rec in caplog.records)


def test_a_beam_with_section_modulus_gives_the_bending_stress(tmp_path) -> None:
    """Element 10 of 20 (centre at 11.875 m): the moving force's peak bottom sigma_xx is its static moment
    ``P x (L - x) / L`` over W times a dynamic amplification between 1 and about ``1 + alpha`` for the speed
    parameter ``alpha = v pi / (omega_1 L)`` (Fryba 1999, *Vibration of Solids and Structures under Moving
    Loads*, sec. 1.3); the bound used is ``1 + 2 alpha``."""
    W = 0.05
    rc, _ = _run(tmp_path, "w", f"section_modulus = {W}\n")
    assert rc == 0
    with Results(tmp_path / "w.h5") as r:
        assert r.stress_computed is True
        f1 = float(r.frequencies[0])
    with h5py.File(tmp_path / "w.h5") as f:
        assert "warnings" not in f.attrs
        bottom = float(np.max(np.abs(f["elements/stress"][:, 0, 1, 0])))
    x = SPAN * 9.5 / 20
    static = P * x * (SPAN - x) / SPAN / W
    alpha = SPEED * math.pi / (2 * math.pi * f1 * SPAN)
    assert 1.0 < bottom / static < 1.0 + 2.0 * alpha, (bottom / static, alpha)
