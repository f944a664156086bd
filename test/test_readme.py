"""The README's configuration reference is the schema's own output, and its quickstart is runnable."""

from pathlib import Path

from baxter_ctc.cli import readme_with_schema

README = Path(__file__).resolve().parents[1] / "README.md"


def test_configuration_reference_is_current():
    text = README.read_text()
    assert readme_with_schema(text) == text, "run: baxter-ctc schema --readme README.md"


def test_quickstart_has_exactly_the_two_commands():
    text = README.read_text()
    block = text.split("## Quickstart", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    commands = [line.split("#")[0].strip() for line in block.strip().splitlines()]
    assert commands == ["scripts/quickstart demo", "scripts/quickstart test"]
    ci = (README.parent / ".ci" / "run").read_text()
    assert "scripts/quickstart test" in ci
