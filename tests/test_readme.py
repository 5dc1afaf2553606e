"""The README's "Using it" example runs as written (so the README stays true)."""

from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_using_it_example_runs():
    text = README.read_text()
    start = text.index("```python", text.index("## Using it")) + len("```python")
    code = text[start : text.index("```", start)]
    scope: dict = {}
    exec(compile(code, "README.md (Using it)", "exec"), scope)
    assert not scope["scores"].mask[0]  # move_ahead into the hazard is masked
    assert scope["decision"].intervened and scope["decision"].action != 0
