"""What a run must not replace, and outputs it cannot write: refused before any work (exit code 2).

The files a user has (a finished results file, the partial file and checkpoint of an interrupted run that
``--resume`` could continue, an earlier run's report and figures) are replaced only with ``--overwrite``;
an output path that is a folder or cannot be created is an error naming it, not a traceback after the run.
"""

from __future__ import annotations

import hashlib

import pytest
from conftest import ROOT

from cosim.cli.main import main

PROTO = ROOT / "scenarios" / "prototype.toml"
SHORT = ["--set", "run.duration=0.2", "--set", "run.warmup=1.0"]


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _mine(path, text: str = "mine") -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return _digest(path)


def test_interrupted_run_is_not_replaced_by_a_fresh_one(tmp_path, capsys) -> None:
    out = tmp_path / "kb.h5"
    part = _mine(tmp_path / "kb.partial.h5", "40 s of an interrupted run")
    ck = _mine(tmp_path / "kb.checkpoint.npz", "its checkpoint")
    assert main(["-q", "run", str(PROTO), "-o", str(out), *SHORT]) == 2
    err = capsys.readouterr().err
    assert "kb.partial.h5" in err and "--resume" in err and "--overwrite" in err
    assert _digest(tmp_path / "kb.partial.h5") == part and _digest(tmp_path / "kb.checkpoint.npz") == ck
    assert not out.exists()
    # the traffic command writes the same kind of file: the same guard
    assert main(["-q", "traffic", str(PROTO), "-o", str(out), *SHORT]) == 2
    assert _digest(tmp_path / "kb.partial.h5") == part


def test_partial_file_without_checkpoint_is_refused_too(tmp_path, capsys) -> None:
    _mine(tmp_path / "k.partial.h5")
    assert main(["-q", "run", str(PROTO), "-o", str(tmp_path / "k.h5"), *SHORT]) == 2
    err = capsys.readouterr().err
    assert "k.partial.h5" in err and "--overwrite" in err and "checkpoint" not in err


@pytest.mark.parametrize("which", ["report", "figures"])
def test_earlier_report_and_figures_are_not_replaced(tmp_path, capsys, which: str) -> None:
    out = tmp_path / "foo.h5"
    target = (tmp_path / "foo_report.html") if which == "report" else (tmp_path / "foo_figures" / "deck.png")
    digest = _mine(target, "<html>my notes</html>" if which == "report" else "my figure")
    args = ["-q", "run", str(PROTO), "-o", str(out), *SHORT, "--set", "output.figures=true"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert target.name in err or target.parent.name in err
    assert _digest(target) == digest and not out.exists()
    # without the output that would replace it, the run goes ahead (and leaves the user's file alone)
    skip = "--no-report" if which == "report" else "--no-figures"
    assert main([*args, skip, "--no-figures" if which == "report" else "--no-report"]) == 0
    assert out.exists() and _digest(target) == digest


def test_output_that_is_a_folder_or_cannot_be_created(tmp_path, capsys) -> None:
    folder = tmp_path / "adir.h5"
    folder.mkdir()
    assert main(["-q", "run", str(PROTO), "-o", str(folder), "--overwrite", *SHORT]) == 2
    err = capsys.readouterr().err
    assert "adir.h5" in err and "is a folder" in err
    blocked = tmp_path / "file"
    blocked.write_text("a file where a folder should be")
    assert main(["-q", "run", str(PROTO), "-o", str(blocked / "sub" / "x.h5"), *SHORT]) == 2
    err = capsys.readouterr().err
    assert "x.h5" in err and "cannot be created" in err
