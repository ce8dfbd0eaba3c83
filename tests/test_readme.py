"""The README's Python snippets run as pasted, in order, in one namespace (so they cannot rot)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)


def test_the_readme_has_python_snippets():
    assert len(python_blocks(README.read_text())) >= 3


def test_the_readme_snippets_run_as_pasted(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # anything a snippet writes lands here
    namespace: dict = {}
    for i, block in enumerate(python_blocks(README.read_text())):
        exec(compile(block, f"README.md python block {i + 1}", "exec"), namespace)
    # what the snippets say they produce
    assert namespace["morph"].voxels.shape == (64, 11, 11, 11)
    assert namespace["morph"].descriptors.shape == (64, 6)
    score = np.asarray(namespace["result"].score)
    assert score.shape == (64,) and np.all((score >= 0) & (score <= 1))
    assert "<mujoco" in namespace["xml"]
    assert namespace["y"].shape == (12,)
