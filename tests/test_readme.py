"""The README's promises: its Python example runs, CI runs the README's test command, and every
page and figure it links exists."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_the_python_example_runs(fmu_path, capsys):
    code = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out[-1].endswith("False")   # the Table I 1-period gait is unstable


def test_ci_runs_the_readme_test_command():
    commands = re.search(r"```sh\n(.*?)```", README, re.S).group(1).splitlines()
    test = next(c for c in commands if "pytest" in c).split("#")[0].strip()
    ci = (ROOT / ".ci" / "run").read_text()
    for part in test.split("&&")[1:]:   # after the install, which CI does quietly
        assert part.strip() in ci, part


def test_every_linked_page_and_figure_exists():
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for link in re.findall(r"\]\(([^)#]+)\)", page.read_text()):
            if link.startswith("http"):
                continue
            assert (page.parent / link).exists(), f"{page.name} links {link}, which is missing"
