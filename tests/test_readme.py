"""The README stays a user's document that matches the code."""

from __future__ import annotations

import re

from cosim.cli.main import build_parser
from cosim.core.schema import markdown_table
from cosim.scenario.model import key_rows

from conftest import ROOT

README = (ROOT / "README.md").read_text()


def test_every_scenario_key_is_documented() -> None:
    missing = [k for k, *_ in key_rows() if f"`{k}`" not in README]
    assert not missing, f"README does not document: {missing}"


def test_the_key_table_is_the_schema() -> None:
    """The README's table of every key is what ``python -m cosim.scenario`` prints: no default,
    unit or meaning in the README can drift from the code."""
    block = README.split("<!-- keys:start -->\n", 1)[1].split("<!-- keys:end -->", 1)[0]
    assert block == markdown_table(key_rows())


def test_quick_start_is_two_commands_and_ci_runs_the_test_command() -> None:
    block = README.split("## Quick start", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    cmds = [line for line in block.strip().splitlines() if line.strip()]
    assert len(cmds) == 2
    assert cmds[0].startswith("pip install .") and "cosim run scenarios/prototype.toml" in cmds[0]
    ci = (ROOT / ".ci" / "run").read_text()
    assert cmds[1] in ci


def test_every_subcommand_is_documented() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in sub.choices:
        assert f"cosim {name}" in README, name


def test_no_absolute_paths_of_this_machine() -> None:
    for path in list(ROOT.glob("**/*.py")) + list(ROOT.glob("**/*.toml")) + [ROOT / "README.md"]:
        if ".git" in path.parts or "build" in path.parts:
            continue
        text = path.read_text(errors="ignore")
        # machine paths: the work tree, root's home, pytest's temporary folders (pattern split so it
        # does not match itself)
        pattern = "/" + "work/|/" + "root/\\.|/" + "tmp/pytest"
        assert not re.search(pattern, text), path


def test_the_python_example_runs(tmp_path) -> None:
    """The README's "From Python" block, on a short run of the main job (its file name replaced)."""
    from cosim.cli.main import main

    block = README.split("From Python:", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    out = tmp_path / "example.h5"
    assert main(["-q", "run", str(ROOT / "scenarios" / "prototype.toml"), "-o", str(out), "--set", "run.duration=0.5",
                 "--set", "run.warmup=2.0", "--no-figures", "--no-report"]) == 0
    code = block.replace('"results/prototype-busy-good.h5"', repr(str(out)))
    assert repr(str(out)) in code
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)  # noqa: S102 - the README's own example
    assert scope["w"].shape[1] == 3 and scope["s"].shape[1:] == (2, 3) and scope["d"].ndim == 1
