"""CI runs exactly the test command the README gives a user."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _command_lines(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.startswith("python3 -m venv .venv") and "pytest" in line]


def test_ci_runs_the_readme_test_command_verbatim():
    readme = _command_lines((ROOT / "README.md").read_text())
    ci = _command_lines((ROOT / ".ci" / "run").read_text())
    assert len(readme) == 1, f"README.md should give one test command line, found {readme}"
    assert ci == readme
