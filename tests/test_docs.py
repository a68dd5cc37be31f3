"""The docs that are derived from the code stay in step with it."""

from pathlib import Path

from frictionstage.friction import laws_table

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_friction_law_table_is_the_registry():
    assert laws_table(builtin_only=True) in (DOCS / "friction_laws.md").read_text()


def _python_blocks(path: Path) -> list[str]:
    blocks, current, inside = [], [], False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("```python"):
            inside, current = True, []
        elif line.startswith("```") and inside:
            inside = False
            blocks.append("\n".join(current))
        elif inside:
            current.append(line)
    return blocks


#: The pages whose Python examples run as they stand (each page's blocks in turn, in one
#: namespace); the others need a file first (an FMU, a study's store).
EXECUTED = ("README.md", "docs/bondgraph.md", "docs/drive_schedules.md", "docs/datasheet.md")


def test_the_python_examples_of_the_manual_run_as_written(tmp_path, monkeypatch):
    """Every Python block of the pages in EXECUTED runs, in a fresh folder, as printed: an
    example that no longer matches the API fails here."""
    import contextlib
    import io

    root = DOCS.parent
    monkeypatch.chdir(tmp_path)
    for page in EXECUTED:
        blocks = _python_blocks(root / page)
        assert blocks, page
        namespace: dict = {"__name__": "__docs__"}
        for k, code in enumerate(blocks):
            with contextlib.redirect_stdout(io.StringIO()):
                exec(compile(code, f"{page}[python block {k}]", "exec"), namespace)  # noqa: S102
    assert (tmp_path / "problem.toml").is_file()  # what the README's example writes
