"""The documents stay true to the code: the README's configuration reference is the one generated
from the pydantic models, its commands and options exist, its links resolve, and the user's
documents (README.md, docs/*.md) name no commit and no "fast day" (that history is CHANGELOG.md's).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from pydantic import BaseModel, Field

from uhi_sim import config_reference
from uhi_sim.cli import cli

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: documents generated from result files by the benchmarks: their links are checked once they exist
GENERATED = {ROOT / "docs" / "performance.md"}


def user_documents() -> list[Path]:
    return [README, *sorted((ROOT / "docs").glob("*.md"))]


def all_documents() -> list[Path]:
    return [*user_documents(), ROOT / "tests" / "README.md", ROOT / "CHANGELOG.md"]


# ----------------------------------------------------------------------------------------------
# the configuration reference


def test_readme_holds_the_generated_configuration_reference():
    block = config_reference.block(README.read_text(encoding="utf-8"))
    assert block is not None, f"README.md lacks the markers {config_reference.BEGIN!r} ... {config_reference.END!r}"
    assert block == config_reference.reference_markdown(), (
        "README.md's configuration reference differs from the code's; run "
        "`python -m uhi_sim.config_reference --write README.md`")


def test_reference_lists_every_key_with_its_default_and_range():
    rows = {key: (kind, default, text) for key, kind, default, text in config_reference.fields()}
    assert rows["render.sun_bin"] == ("float, 0..10", "`0`", rows["render.sun_bin"][2])
    assert rows["mesh.wall_angle"][:2] == ("float, (0, 90)", "`75`")
    assert rows["sun.positions[].elevation"][0] == "float, (0, 90]"
    assert rows["render.max_pixels"][1] == "`2e9`"
    assert rows["name"][1] == rows["period.start"][1] == "required"
    assert rows["effects"][:2] == ("list, each one of `direct`, `transmission`, `sky`, `global`, `reflected`, `longwave`, `surface_temperature`, `tmrt`, `utci`, at least 1",
                                   "`[direct]`")
    assert rows["render.strategy"][1] == "`orphan`"
    assert "base_dir" not in rows  # internal, not a key
    # the transmissivity keys are listed once, under the top-level section
    assert "transmissivity.leaf_on" in rows and "configurations[].transmissivity.leaf_on" not in rows
    assert "the keys of `transmissivity`" in rows["configurations[].transmissivity"][2]


def test_reference_cells_stay_in_their_column():
    table = config_reference.reference_markdown()
    for line in table.splitlines():
        assert len(re.findall(r"(?<!\\)\|", line)) == 5, line
        assert not re.search(r"<[A-Za-z/]", line), f"would render as an HTML tag: {line}"


def test_a_field_without_description_is_refused():
    class Section(BaseModel):
        documented: int = Field(default=1, description="[1] has one")
        undocumented: int = 2

    with pytest.raises(ValueError, match="undocumented"):
        config_reference.fields(Section)


def test_write_replaces_only_the_block(tmp_path):
    doc = tmp_path / "README.md"
    doc.write_text(f"before\n{config_reference.BEGIN}\nstale\n{config_reference.END}\nafter\n", encoding="utf-8")
    assert config_reference.main(["--write", str(doc)]) == 0
    text = doc.read_text(encoding="utf-8")
    assert text.startswith("before\n") and text.endswith(f"{config_reference.END}\nafter\n")
    assert config_reference.block(text) == config_reference.reference_markdown()
    with pytest.raises(ValueError, match="markers"):
        config_reference.replace_block("no markers here")


# ----------------------------------------------------------------------------------------------
# the README as a user's document


def test_readme_is_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= 400, f"README.md has {n} lines; move detail to docs/"


def _code(text: str) -> list[str]:
    """Every code span and every line of a fenced code block."""
    blocks = re.findall(r"```[^\n]*\n(.*?)```", text, flags=re.S)
    rest = re.sub(r"```[^\n]*\n.*?```", "", text, flags=re.S)
    return [line for b in blocks for line in b.splitlines()] + re.findall(r"`([^`\n]+)`", rest)


def _commands(text: str) -> list[tuple[list[str], list[str]]]:
    """Each ``uhi-sim SUB [SUB] ... --option`` shown in code: (the subcommand path, its options)."""
    found = []
    for code in _code(text):
        for m in re.finditer(r"(?:^|[\s(])uhi-sim((?: [a-z][a-z-]*)+)([^#|]*)", code):
            words = m.group(1).split()
            options = re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", m.group(2))
            found.append((words, options))
    return found


def _resolve(words: list[str]):
    command, path = cli, []
    for w in words:
        sub = getattr(command, "commands", {}).get(w)
        if sub is None:
            break
        command, path = sub, [*path, w]
    return command, path


@pytest.mark.parametrize("doc", [README, ROOT / "docs" / "method.md", ROOT / "docs" / "accuracy.md"],
                         ids=lambda p: p.name)
def test_shown_commands_and_options_exist(doc):
    commands = _commands(doc.read_text(encoding="utf-8"))
    if doc == README:
        assert len(commands) >= 10
    for words, options in commands:
        command, path = _resolve(words)
        assert path, f"{doc.name}: 'uhi-sim {' '.join(words)}' is not a uhi-sim command"
        assert not hasattr(command, "commands"), f"{doc.name}: 'uhi-sim {' '.join(path)}' needs a subcommand"
        known = {o for p in command.params for o in p.opts} | {"--help"}
        for opt in options:
            assert opt in known, f"{doc.name}: 'uhi-sim {' '.join(path)}' has no option {opt} (has {sorted(known)})"


def test_python_modules_shown_exist():
    for doc in all_documents():
        if not doc.exists():
            continue
        for code in _code(doc.read_text(encoding="utf-8")):
            for name in re.findall(r"python -m ([A-Za-z_][\w.]*)", code):
                top = name.split(".")[0]
                if top == "benchmarks" and not (ROOT / "benchmarks").is_dir():
                    continue  # the development benchmarks live beside the package, in a checkout only
                parts = name.split(".")
                base = ROOT.joinpath(*parts)
                assert (base.with_suffix(".py").is_file() or (base / "__main__.py").is_file()
                        or top in ("pytest", "venv")), f"{doc.name}: no module {name}"


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    return {_slug(h) for h in re.findall(r"^#+ (.+)$", text, flags=re.M)}


def test_links_resolve():
    for doc in all_documents():
        assert doc.exists(), f"{doc.relative_to(ROOT)} is missing"
        text = re.sub(r"```.*?```", "", doc.read_text(encoding="utf-8"), flags=re.S)
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+://", target):
                continue
            file, _, anchor = target.partition("#")
            path = (doc.parent / file).resolve() if file else doc
            if path in GENERATED and not path.exists():
                continue
            assert path.exists(), f"{doc.relative_to(ROOT)}: link to a missing file {target}"
            if anchor and path.suffix == ".md":
                assert anchor in _anchors(path), f"{doc.relative_to(ROOT)}: no heading for {target}"


# ----------------------------------------------------------------------------------------------
# no lab notes in the user's documents

HEX_WORD = re.compile(r"(?<![\w.-])[0-9a-f]{7,40}(?![\w-])")
DAY_NOTE = re.compile(r"\b(fast|slow)(er|est)? days?\b", re.I)


def commits_named(text: str, repo: Path = ROOT) -> list[str]:
    """The words of ``text`` that look like abbreviated commit hashes and are commits of ``repo``."""
    found = []
    for word in sorted(set(HEX_WORD.findall(text))):
        done = subprocess.run(["git", "-C", str(repo), "cat-file", "-e", f"{word}^{{commit}}"],
                              capture_output=True)
        if done.returncode == 0:
            found.append(word)
    return found


def _git_checkout() -> bool:
    if shutil.which("git") is None:
        return False
    done = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "HEAD"], capture_output=True)
    return done.returncode == 0


needs_git = pytest.mark.skipif(not _git_checkout(), reason="not a git checkout (no commits to look up)")


@needs_git
def test_the_commit_check_finds_a_commit():
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=7", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    assert commits_named(f"measured on `{head}` and on cafe0123456789") == [head]
    assert commits_named("a 1000000 m tower, rgb ffffff0") == []


@needs_git
@pytest.mark.parametrize("doc", user_documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_commit_hashes_in_user_documents(doc):
    named = commits_named(doc.read_text(encoding="utf-8"))
    assert not named, f"{doc.relative_to(ROOT)} names commits {named}: history goes to CHANGELOG.md"


@pytest.mark.parametrize("doc", user_documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_fast_or_slow_days_in_user_documents(doc):
    notes = [m.group(0) for m in DAY_NOTE.finditer(doc.read_text(encoding="utf-8"))]
    assert not notes, f"{doc.relative_to(ROOT)} has lab notes {notes}: history goes to CHANGELOG.md"


def test_the_day_check_finds_lab_notes():
    assert [m.group(0) for m in DAY_NOTE.finditer("on a fast day, then a slower day")] == ["fast day", "slower day"]
