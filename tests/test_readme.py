"""The README is code: its Quick start and its Python examples must stay true."""

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)```", README.read_text(), flags=re.S)


def test_quick_start_has_exactly_two_commands():
    text = README.read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```\w*\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1
    lines = [ln for ln in blocks[0].splitlines() if ln.strip()]
    assert len(lines) == 2
    assert lines[0].startswith("pip install . && piezo-control reproduce")
    assert lines[1] == 'pip install ".[test]" && python -m pytest'


def test_python_examples_run():
    import matplotlib.pyplot as plt

    namespace = {}
    code = "\n".join(_blocks("python"))
    assert "sampled_piezo_plant" in code and "simulate" in code
    exec(compile(code, str(README), "exec"), namespace)  # noqa: S102 - the README's own code
    assert namespace["exact"].success
    plt.close("all")
