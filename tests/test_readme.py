"""The README and the docs pages stay true: their Python snippets run as written, and every
relative link (file and #anchor) points at something that exists."""

import doctest
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# The user-facing pages; docs/design/ holds notes with illustrative code, not run.
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
ALL_MARKDOWN = [README, *sorted((ROOT / "docs").rglob("*.md"))]

FENCE = re.compile(r"^```python\n(.*?)^```", re.M | re.S)


def python_blocks(page: Path) -> list:
    """The page's ```python blocks, in order, each with the line it starts on."""
    text = page.read_text()
    return [(text.count("\n", 0, m.start()) + 2, m.group(1)) for m in FENCE.finditer(text)]


def run_page(page: Path) -> dict:
    """Run a page's blocks in one namespace, top to bottom, as a reader would paste them;
    a block written as a console session (``>>>``) is checked as a doctest."""
    scope: dict = {}
    for line, code in python_blocks(page):
        where = f"{page.relative_to(ROOT)}:{line}"
        if code.lstrip().startswith(">>>"):
            test = doctest.DocTestParser().get_doctest(code, scope, where, str(page), line - 1)
            runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
            runner.run(test)
            assert runner.failures == 0, f"the doctest at {where} failed (output above)"
            scope.update(test.globs)
        else:
            exec(compile(code, where, "exec"), scope)
    return scope


def test_readme_quick_start_and_wrap_example_run():
    blocks = python_blocks(README)
    assert len(blocks) == 2, "the README has two snippets: the quick start and wrapping your own env"
    quick: dict = {}
    exec(compile(blocks[0][1], "README.md (quick start)", "exec"), quick)
    env, info = quick["env"], quick["info"]
    # the always-right agent is overridden, and the 6-step lookahead keeps the pole within the spec
    assert env.episode_interventions > 0
    assert info["safedec"]["prefix_robustness"] >= 0
    assert quick["decision"].action in (0, 1)
    wrap: dict = {}
    exec(compile(blocks[1][1], "README.md (wrap your own env)", "exec"), wrap)
    record = wrap["info"]["safedec"]
    # right from the start is the cliff in the env's own table, so HCD must have replaced it
    _, _, cliff_reward, _ = wrap["P"][36][1][0]  # state 36: the start, row 3 col 0
    assert cliff_reward == -100
    assert record["intervened"] and record["action"] != 1
    assert wrap["info"]["cost"] == 0.0 and record["mask"].any()


def test_using_page_shield_example_runs():
    scope = run_page(ROOT / "docs" / "using.md")
    assert not scope["scores"].mask[0]  # move_ahead into the hazard is masked
    assert scope["decision"].intervened and scope["decision"].action != 0


@pytest.mark.parametrize("page", [p for p in PAGES if p != README and python_blocks(p)], ids=lambda p: p.name)
def test_docs_page_snippets_run(page):
    run_page(page)


def github_anchors(page: Path) -> set:
    """The #anchors GitHub makes for a page's headings (lower case, punctuation but - and _
    dropped, spaces to -, repeats numbered)."""
    seen: dict = {}
    anchors = set()
    in_code = False
    for line in page.read_text().splitlines():
        if line.startswith("```"):
            in_code = not in_code
        if in_code or not re.match(r"#{1,6} ", line):
            continue
        slug = re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


LINK = re.compile(r"\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", ALL_MARKDOWN, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    broken = []
    prose = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.M | re.S)  # code is not links
    prose = re.sub(r"`[^`\n]*`", "", prose)
    for target in LINK.findall(prose):
        if re.match(r"[a-z]+:", target):  # http(s), mailto: not checked here
            continue
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.exists():
            broken.append(f"{target} (no such file)")
        elif anchor and file.suffix == ".md" and anchor not in github_anchors(file):
            broken.append(f"{target} (no heading #{anchor} in {file.relative_to(ROOT)})")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


def test_readme_is_short_and_keeps_the_test_command():
    lines = README.read_text().splitlines()
    assert len(lines) <= 250, f"the README is {len(lines)} lines; move detail to docs/"
    # .ci/run reads the first `pip install` line after this marker
    marker = lines.index("<!-- test-command -->")
    command = next(line for line in lines[marker:] if line.startswith("pip install"))
    assert "python -m pytest" in command and "cargo test" in command


def test_modes_table_rcd_acts_only_through_decide():
    """The table of modes says RCD masks nothing, so ``env.step(a)`` executes ``a``: the quick
    start's always-right agent then falls under ``rcd`` where ``hcd`` overrides it."""
    import gymnasium as gym

    import safedec_env as sd

    outcomes = {}
    for mode in ("hcd", "rcd"):
        env = sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(theta) < 0.1)",
                                variables=("x", "x_dot", "theta", "theta_dot"),
                                dynamics="simulate", horizon=6, mode=mode)
        env.reset(seed=0)
        for _ in range(40):
            _, _, terminated, truncated, info = env.step(1)
            if terminated or truncated:
                break
        outcomes[mode] = (env.episode_interventions, info["safedec"]["prefix_robustness"])
    assert outcomes["rcd"][0] == 0 and outcomes["rcd"][1] < 0
    assert outcomes["hcd"][0] > 0 and outcomes["hcd"][1] >= 0


def test_no_code_cites_the_readme():
    """Constants and rules are explained in docs/ (results, design notes), which code may cite; the README
    is a five-minute overview whose sections move, so code that cites it goes stale."""
    sources = [p for folder in ("python", "rust_core/src", "src", "examples", "benchmarks", "scripts")
               for p in (ROOT / folder).rglob("*") if p.suffix in (".py", ".pyi", ".rs")]
    assert sources
    citing = [f"{p.relative_to(ROOT)}:{n}" for p in sources
              for n, line in enumerate(p.read_text().splitlines(), 1) if "README" in line]
    assert not citing, "cite docs/ (results.md, design/*.md) instead of the README at " + ", ".join(citing)
