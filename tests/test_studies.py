"""The report's roughness study (section 4.1) in small: worse road -> larger EMTL and fatigue damage."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.sumo]


def test_worse_road_gives_larger_emtl_and_damage(tmp_path) -> None:
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from study_roughness import run

    rows = run(duration=10.0, out=tmp_path)
    emtl = [-r["extreme_emtl"] for r in rows]
    dmg = [r["max_damage_per_hour"] for r in rows]
    print("\n".join(f"{r['class']:<10} EMTL {r['extreme_emtl']:.4g} N  gamma0 {r['max_damage_per_hour']:.4g}" for r in rows))
    assert emtl == sorted(emtl) and len(set(emtl)) == 4, emtl
    assert dmg == sorted(dmg) and len(set(dmg)) == 4, dmg
    # the static share is the floor: a very good road stays within ~50 % of the poor road's EMTL
    assert emtl[0] > 0.3 * emtl[-1]
