"""The files a scenario reads besides itself, and a digest of the scenario together with their contents.

A scenario names its data files by path (a modal file, a measured road profile, the site's counts, speeds,
WIM records and class map, or a site file that names them); two runs of the same scenario text with edited
data files are different runs.  :func:`content_digest` is what ``cosim run --resume`` compares
(:func:`cosim.pipeline.checkpoint.scenario_hash`) and what names a study's runs
(:func:`cosim.study.spec.scenario_key`): the scenario text plus the SHA-256 of every input file, so a resume
after an edit of ``counts.csv`` is refused and a study rerun runs again what the edit changed.

May import: :mod:`cosim.core`, :mod:`cosim.scenario`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from cosim.scenario.model import Scenario


def _resolve(base: Path, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else base / p


def input_files(scenario: Scenario) -> list[tuple[str, Path]]:
    """``(key, path)`` of every file the scenario reads besides itself, resolved as the run resolves them."""
    base = Path(scenario.base_dir or ".")
    out: list[tuple[str, Path]] = []
    if scenario.bridge.model == "modal-file" and scenario.bridge.path:
        out.append(("bridge.path", _resolve(base, scenario.bridge.path)))
    if scenario.road.profile:
        out.append(("road.profile", _resolve(base, scenario.road.profile)))
    if scenario.traffic.source == "site" and scenario.traffic.site is not None:
        from cosim.scenario.site import site_of

        site = site_of(scenario)
        if not site.inline:
            out.append(("traffic.site", Path(site.source)))
        cfg = site.config
        for name in ("counts", "speeds", "wim", "class_map"):
            p = site.path(getattr(cfg, name))
            if p is not None:
                out.append((site.key(name), p))
    return out


def file_digest(path: Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's bytes (``"missing"`` when it cannot be read)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            while block := f.read(chunk):
                h.update(block)
    except OSError:
        return "missing"
    return h.hexdigest()


def content_digest(scenario: Scenario, text: str | None = None) -> str:
    """SHA-256 of the scenario text (``text``, default :meth:`Scenario.to_toml`) and of the contents of its
    :func:`input_files`, each after its key (a scenario without input files: the SHA-256 of its text alone)."""
    h = hashlib.sha256((scenario.to_toml() if text is None else text).encode("utf-8"))
    for key, path in input_files(scenario):
        h.update(f"\n{key}={file_digest(path)}".encode())
    return h.hexdigest()
