"""Layering and optional dependencies: what importing a package pulls in."""

import subprocess
import sys

CHECK = """
import sys
{imports}
loaded = sorted(m for m in {forbidden!r} if m in sys.modules)
assert not loaded, loaded
"""


def run(imports: str, forbidden: list[str]) -> None:
    code = CHECK.format(imports=imports, forbidden=forbidden)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


def test_minik_env_imports_nothing_above_it():
    run("import minik_env, minik_env.env, minik_env.spec, minik_env.onboard, minik_env.batch",
        ["controllers", "evaluation", "training", "minik_cli"])


def test_the_cli_and_the_ppo_controller_need_no_torch():
    # minik demo / run / bench, and ppo:PATH, work with the base install; only minik train needs the rl extra
    run("import minik_cli; minik_cli.build_parser(); import controllers; controllers.make_controller('law')",
        ["torch", "stable_baselines3"])
