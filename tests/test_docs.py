"""The docs stay complete and true without building them: every public name has an entry in the
API reference, the README stays a front page, and its commands are the ones CI runs."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import adaptive_tracking

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
CI = ROOT / ".ci" / "run"


def autosummary_entries(text: str) -> list[str]:
    """Names listed inside the ``.. autosummary::`` blocks of one reST source."""
    entries, inside = [], False
    for line in text.splitlines():
        if line.startswith(".. autosummary::"):
            inside = True
        elif inside and line and not line[0].isspace():
            inside = False
        elif inside and line.strip() and not line.strip().startswith(":"):
            entries.append(line.strip().lstrip("~"))
    return entries


def test_every_public_name_has_an_api_reference_entry_under_its_public_path():
    entries = [entry for source in sorted((DOCS / "api").glob("*.rst"))
               for entry in autosummary_entries(source.read_text(encoding="utf-8"))]
    public = {f"adaptive_tracking.{name}" for name in adaptive_tracking.__all__}
    missing = sorted(public - set(entries))
    assert not missing, f"public names without an entry in docs/api/*.rst: {missing}"
    not_public = sorted(set(entries) - public)
    assert not not_public, f"docs/api/*.rst lists names outside adaptive_tracking.__all__: {not_public}"
    assert len(entries) == len(set(entries)), "a name is listed twice in docs/api/*.rst"


def test_the_api_reference_documents_public_paths_only():
    # the modules that define the public names are moving: every autodoc target and autosummary
    # entry is adaptive_tracking.<public name>, never an internal module path
    public = {f"adaptive_tracking.{name}" for name in adaptive_tracking.__all__}
    for source in (DOCS / "api").glob("*.rst"):
        text = source.read_text(encoding="utf-8")
        targets = re.findall(r"^\s*\.\. (?:auto\w+|currentmodule|module):: *(\S+)", text, flags=re.M)
        for target in targets + autosummary_entries(text):
            assert target in public, f"docs/api/{source.name} documents {target}, not a public path"


def test_the_guide_toctree_globs_guide_pages_so_new_pages_join():
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    toctrees = re.findall(r"```\{toctree\}\n(.*?)```", index, flags=re.S)
    guide = [tree for tree in toctrees if "guide/*" in tree.splitlines()]
    assert guide and ":glob:" in guide[0], "docs/index.md: the guide toctree must glob guide/*"
    for page in sorted((DOCS / "guide").glob("*.md")):
        first = page.read_text(encoding="utf-8").splitlines()[0]
        assert first.startswith("# "), f"{page.name} must start with its '# Title'"


def test_readme_is_a_front_page_of_at_most_300_lines():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 300, f"README.md has {len(lines)} lines; move topics to docs/guide/"


def test_readme_names_the_commands_ci_runs():
    """The README's test command is .ci/run's install + pytest, and its docs command is CI's."""
    readme = README.read_text(encoding="utf-8")
    ci_commands = [line.strip() for line in CI.read_text(encoding="utf-8").splitlines()
                   if line.startswith("python -m ")]
    install = next(shlex.split(c) for c in ci_commands
                   if c.startswith("python -m pip install") and ".[" in c)
    target = install[-1]  # the project with its extras, ".[test,...]"
    pytest_command = next(c for c in ci_commands if c.startswith("python -m pytest"))
    sphinx_command = next(c for c in ci_commands if c.startswith("python -m sphinx"))
    assert f'pip install "{target}" && {pytest_command}' in readme
    assert sphinx_command in readme
    # the docs build runs before the tests
    assert ci_commands.index(sphinx_command) < ci_commands.index(pytest_command)
