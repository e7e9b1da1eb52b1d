"""The README's Python API example runs as written (in a temporary directory with an ``out/`` folder)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def test_the_python_api_example_runs(tmp_path, monkeypatch):
    section = README.read_text().split("## Python API", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    (tmp_path / "out").mkdir()
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(code, "README.md (Python API)", "exec"), namespace)
    assert (tmp_path / "out" / "ball.svb").is_file()
    assert namespace["frame"].image.shape == (240, 320, 3) and (namespace["frame"].mask == 1).sum() > 100
    assert len(namespace["mesh"].faces) == namespace["bake"].volumes[0].triangle_count
