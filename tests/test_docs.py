from pathlib import Path

from tools.paramdoc import markdown_rows

ROOT = Path(__file__).resolve().parents[1]


def test_readme_parameter_table_is_generated_from_the_one_table():
    readme = (ROOT / "README.md").read_text()
    for row in markdown_rows():
        assert row in readme, f"README is stale, run python -m tools.paramdoc --readme: {row}"
