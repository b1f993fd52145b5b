"""``cosim report`` on the partial file of a run that finishes while the report is written.

The run's closing rewrites metadata that the report's open reader holds, and renames the partial file: the
report used to end in h5py errors ("invalid dataset size, likely file corruption", then "results file not
found").  It now reports the finished file, with a warning.  The run is a real ``cosim run`` in another
process (as a user's would be: in one process HDF5 shares the open file between writer and reader, and the
writer's close waits for the reader); the report's ``figures`` argument (an iterable, consumed while the
partial file is open) waits for the run's end, so the run closes its file in the middle of the report, every
time.
"""

from __future__ import annotations

import subprocess
import sys
import time

from conftest import force_on_beam_text

from cosim.io.reader import Results, finished_meanwhile
from cosim.viz.report import write_report


def test_the_report_of_a_partial_file_whose_run_finishes_meanwhile(tmp_path, caplog) -> None:
    toml = tmp_path / "late.toml"
    toml.write_text(force_on_beam_text("late", 20.0))
    out, part = tmp_path / "late.h5", tmp_path / "late.partial.h5"
    run = subprocess.Popen([sys.executable, "-m", "cosim", "-q", "run", str(toml), "-o", str(out), "--no-report",
                            "--set", "output.flush_interval=0.2"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    t0 = time.monotonic()
    while True:  # until the partial file opens and streams
        try:
            with Results(part) as r:
                if r.history_length() > 0:
                    break
        except Exception:  # noqa: BLE001 - not created, or still in its set-up
            pass
        assert run.poll() is None and time.monotonic() - t0 < 120, "the run ended before its partial file was read"
        time.sleep(0.05)

    def the_run_ends():
        run.communicate(timeout=300)
        yield from ()

    with caplog.at_level("WARNING"):
        page = write_report(part, tmp_path, figures=the_run_ends())
    assert run.returncode == 0, run.stdout
    assert out.exists() and not part.exists()
    assert finished_meanwhile(part) == out
    assert page == tmp_path / "late_report.html"
    assert "COMPLETE: the run finished cleanly" in page.read_text()
    assert any("finished while the report of late.partial.h5" in rec.message for rec in caplog.records)
