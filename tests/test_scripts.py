"""The scripts under scripts/: by default they write under out/, never into docs/ (the docs are regenerated on
purpose, by passing the docs paths explicitly)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SCRIPTS = sorted((Path(__file__).resolve().parents[1] / "scripts").glob("*.py"))


def argparse_defaults(path: Path) -> dict[str, str]:
    """``{option: source of its default}`` of every ``add_argument(..., default=...)`` call in a script."""
    defaults = {}
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_argument":
            for keyword in node.keywords:
                if keyword.arg == "default":
                    name = node.args[0].value if node.args and isinstance(node.args[0], ast.Constant) else "?"
                    defaults[name] = ast.unparse(keyword.value)
    return defaults


def test_the_scan_sees_output_defaults():
    # the scan must find the output options of the scripts that write figures, or the test below proves nothing
    defaults = {path.stem: argparse_defaults(path) for path in SCRIPTS}
    assert "out/figures/img/sensor_calibration.png" in defaults["calibrate_sensor"]["--png"]
    assert "out/figures" in defaults["onboard_noise_study"]["--out"]
    assert "out/figures/data/estimator_noise.json" in defaults["estimator_noise_experiment"]["--out"]


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_no_script_writes_into_docs_by_default(path):
    into_docs = {name: source for name, source in argparse_defaults(path).items() if "docs" in source}
    assert not into_docs, f"{path.name}: defaults point into docs/ (use out/): {into_docs}"
