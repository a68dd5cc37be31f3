"""The docs that are derived from the code stay in step with it."""

from pathlib import Path

from frictionstage.friction import laws_table

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_friction_law_table_is_the_registry():
    assert laws_table(builtin_only=True) in (DOCS / "friction_laws.md").read_text()
