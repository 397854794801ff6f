"""The documentation is self-contained: links resolve inside the repository, nothing cites a
document outside it, and every name acstudy exports is documented on the protocols page or on
the API page."""

import re
import subprocess
from pathlib import Path

import pytest

import acstudy

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md",
                                               ROOT / "examples" / "plugin-template" / "README.md"]
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)\s]*)?\)")
# the developers' documents outside the repository (pattern built from parts, so this file
# does not itself match it)
OUTSIDE = re.compile("|".join([r"REFERENCE" + r" section", r"REFERENCE" + r"\.md",
                               r"DESIGN" + r"\.md", r"\.\./" + "shared", "/work/" + "shared"]))


def tracked_files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    return [ROOT / name for name in listed.stdout.splitlines()]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    missing = [target for target in LINK.findall(page.read_text())
               if not target.startswith(("http://", "https://", "mailto:"))
               and not (page.parent / target).exists()]
    assert missing == []


def test_no_file_refers_to_a_document_outside_the_repository():
    offenders = []
    for path in tracked_files():
        if path.suffix not in {".py", ".md", ".toml", ".txt", ".cfg"} or not path.is_file():
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if OUTSIDE.search(line) and path != Path(__file__).resolve():
                offenders.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert offenders == []


def test_every_export_is_on_the_protocols_or_the_api_page():
    text = (ROOT / "docs" / "protocols.md").read_text() + (ROOT / "docs" / "api.md").read_text()
    missing = [name for name in acstudy.__all__
               if name != "__version__" and f"`{name}" not in text and f"{name}(" not in text]
    assert missing == []
