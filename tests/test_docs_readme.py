"""The README is a front door: short, every link resolves, every ``pap`` command and flag it shows exists.

The same link and command checks run on the docs pages (``docs/**/*.md``), where the README's
reference detail moved to.
"""

import argparse
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOC_PAGES = sorted((ROOT / "docs").rglob("*.md"))
PAGES = [README, *DOC_PAGES]
MAX_README_LINES = 250


def _ids(p: Path) -> str:
    return str(p.relative_to(ROOT))


def _prose(text: str) -> str:
    """``text`` without its fenced code blocks (links inside code are not links)."""
    return re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)


def _links(text: str) -> list[str]:
    """Targets of Markdown links and images, and of HTML ``src``/``href`` attributes, outside code."""
    prose = re.sub(r"`[^`\n]*`", "", _prose(text))
    md = re.findall(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", prose)
    html = re.findall(r"""(?:src|href)=["']([^"']+)["']""", prose)
    return md + html


def test_readme_is_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n < MAX_README_LINES, f"README.md has {n} lines; the front door stays under {MAX_README_LINES} (reference detail goes to docs/)"


def test_readme_has_the_front_door():
    text = README.read_text(encoding="utf-8")
    assert "docs/img/trace_chair.png" in text  # the one picture
    for needed in ("make demo", "make test", "pap predict", "--vlm-base-url", "--vlm qwen:", "```python"):
        assert needed in text, needed
    for page in ("docs/pipeline.md", "docs/paper-to-code.md", "docs/presets.md", "docs/methods.md"):
        assert f"]({page})" in text, f"README.md does not link {page}"


@pytest.mark.parametrize("page", PAGES, ids=_ids)
def test_relative_links_resolve(page):
    bad = []
    for target in _links(page.read_text(encoding="utf-8")):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):  # http:, mailto:, in-page anchors
            continue
        path = target.split("#", 1)[0].split("?", 1)[0]
        if not (page.parent / path).exists():
            bad.append(target)
    assert bad == [], f"{_ids(page)}: links to files that do not exist: {bad}"


def test_the_link_check_sees_links():
    links = _links(README.read_text(encoding="utf-8"))
    assert "docs/img/trace_chair.png" in links and "docs/pipeline.md" in links
    assert _links("see `[x](nowhere.md)` and\n```\n[y](gone.md)\n```\n") == []


# ---- pap commands --------------------------------------------------------------------------------

def _pap_commands(text: str) -> list[list[str]]:
    """Every ``pap ...`` command line shown: in fenced shell blocks (continuations joined, comments cut) and in inline code."""
    lines = []
    for lang, body in re.findall(r"^```(\w*)\n(.*?)^```", text, flags=re.M | re.S):
        if lang in ("bash", "sh", "shell", "console", ""):
            lines += [ln.split(" #", 1)[0] for ln in body.replace("\\\n", " ").splitlines()]
    lines += re.findall(r"`(pap [^`]+)`", _prose(text))
    commands = []
    for line in lines:
        for part in re.split(r"&&|;|\|", line):
            words = part.strip().split()
            if words[:1] == ["pap"]:
                try:
                    commands.append(shlex.split(part.strip()))
                except ValueError:  # an unbalanced quote in prose: keep the words
                    commands.append(words)
    return commands


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


@pytest.fixture(scope="module")
def pap_cli():
    """``(top-level help text, {command words: parser})`` from the CLI's own parsers."""
    pytest.importorskip("PIL")
    from pap_agent.cli import build_parser
    from pap_agent.eval.commands import sub_parser

    top = build_parser()
    parsers = {(name,): p for name, p in _subparsers(top).items()}
    parsers.update({("eval", name): sub_parser(name) for name in ("merge", "score", "report", "synth")})
    try:
        from pap_agent.datatools.cli import annotate_parser, qa_parser, stats_parser
        from pap_agent.datatools.pseudo_command import pseudo_parser
    except ModuleNotFoundError as e:  # the datatools extra
        pytest.skip(f"{e.name} is not installed")
    parsers.update({("dataset", "qa"): qa_parser(), ("dataset", "stats"): stats_parser(), ("dataset", "pseudo"): pseudo_parser(), ("annotate",): annotate_parser()})
    return top.format_help(), parsers, {o for a in top._actions for o in a.option_strings}


def _resolve(words: list[str], parsers: dict) -> tuple[tuple[str, ...], list[str]]:
    """The command words of ``pap ARGS`` that name a parser, and the rest."""
    args = words[1:]
    while args and args[0] in ("--compilation-cache", "--no-compilation-cache"):  # options of pap itself
        args = args[2:] if args[0] == "--compilation-cache" else args[1:]
    if len(args) >= 2 and (args[0], args[1]) in parsers:
        return (args[0], args[1]), args[2:]
    return tuple(args[:1]), args[1:]


@pytest.mark.parametrize("page", PAGES, ids=_ids)
def test_pap_commands_exist(page, pap_cli):
    help_text, parsers, global_flags = pap_cli
    commands = _pap_commands(page.read_text(encoding="utf-8"))
    problems = []
    for words in commands:
        cmd, rest = _resolve(words, parsers)
        shown = " ".join(words)
        if cmd not in parsers:
            problems.append(f"{shown!r}: no such command ({' '.join(cmd) or 'none'})")
            continue
        if f"pap {' '.join(cmd)}" not in help_text and cmd[-1] not in help_text:
            problems.append(f"{shown!r}: 'pap {' '.join(cmd)}' is not in pap --help")
        if cmd[0] == "dataset" and len(cmd) == 1 and rest and re.fullmatch(r"[a-z]+", rest[0]):
            problems.append(f"{shown!r}: 'pap dataset {rest[0]}' is not a data tool")
        known = {o for a in parsers[cmd]._actions for o in a.option_strings} | global_flags
        for w in rest:
            flag = w.split("=", 1)[0]
            if flag.startswith("--") and flag != "--" and flag not in known:
                problems.append(f"{shown!r}: 'pap {' '.join(cmd)}' has no option {flag}")
    assert problems == []
    if page == README:
        assert len(commands) >= 8  # the parser found the README's commands


def test_command_check_catches_what_does_not_exist(pap_cli):
    _, parsers, _ = pap_cli
    assert _resolve(["pap", "eval", "merge", "a", "b"], parsers) == (("eval", "merge"), ["a", "b"])
    assert _resolve(["pap", "eval", "PAP-12K/"], parsers) == (("eval",), ["PAP-12K/"])
    assert _resolve(["pap", "frobnicate"], parsers)[0] not in parsers
    found = _pap_commands("```bash\npap predict x.jpg \\\n  --task t --out o  # a comment --nope\n```\nand `pap eval score RUN --recount`.\n")
    assert found == [["pap", "predict", "x.jpg", "--task", "t", "--out", "o"], ["pap", "eval", "score", "RUN", "--recount"]]


def test_readme_flags_exist(pap_cli):
    """A flag the README names outside a ``pap`` command line (``--follow-mask 3``, ``--gaze none``) is an option of some ``pap`` command."""
    _, parsers, global_flags = pap_cli
    known = global_flags.union(*({o for a in p._actions for o in a.option_strings} for p in parsers.values()))
    text = README.read_text(encoding="utf-8")
    spans = re.findall(r"`([^`\n]+)`", _prose(text).replace("\n", " "))
    others = ("vllm ", "pip ", "make ", "ray ", "python ")  # other programs' flags
    flags = {f for s in spans if not s.startswith("pap ") and not any(o in s for o in others) for f in re.findall(r"(?<![\w-])--[a-z][\w-]*", s)}
    assert {"--follow-mask", "--gaze", "--grounder", "--method"} <= flags
    assert sorted(flags - known) == []
