"""README.md is the user guide: quick start and client configuration first, every tool, resource and
prompt the server offers documented, every relative link in README and docs/ resolving."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from mcp import Client

from tapas_mcp.config import load_settings
from tapas_mcp.planning.planners import NAMES
from tapas_mcp.server import build_server

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
# Written on another branch of issue 19 (the dependency lock); tolerated only while absent.
PENDING = {REPO / "docs" / "DEPENDENCIES.md"}


def _section(text: str, heading: str) -> str:
    return text.split(f"\n## {heading}\n", 1)[1].split("\n## ", 1)[0]


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_first_screen_is_the_quick_start_then_the_client_configuration():
    text = README.read_text()
    headings = re.findall(r"^## (.*)$", text, re.M)
    assert headings[0].startswith("Quick start") and headings[1] == "Use it from an MCP client", headings
    quick = _section(text, headings[0])
    assert "\ncd " in quick  # work in the clone: every command is relative to it
    for marker in ("demo-command", "test-command"):  # .ci/run extracts the test command from these
        assert quick.count(f"<!-- {marker}:start -->") == 1 and quick.count(f"<!-- {marker}:end -->") == 1
    assert "requirements.lock" in quick and "docs/DEPENDENCIES.md" in quick
    assert text.index("## Use it from an MCP client") < text.index("## Tools") < text.index("## Configuration")
    # paper and benchmark material lives in docs/, linked from "More"
    more = _section(text, "More")
    assert "docs/PAPER.md" in more and "docs/BENCHMARKS.md" in more
    assert "Table I" not in text.split("## More", 1)[0] and "### Protocol" not in text


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.mark.anyio
async def test_every_tool_resource_and_prompt_is_documented(tmp_path):
    server = build_server(load_settings(env={}, home=str(tmp_path / "home"), sandbox_workers=1))
    async with Client(server) as client:
        tools = {t.name for t in (await client.list_tools()).tools}
        uris = [str(r.uri) for r in (await client.list_resources()).resources]
        uris += [t.uri_template for t in (await client.list_resource_templates()).resource_templates]
        prompts = {p.name for p in (await client.list_prompts()).prompts}
    text = README.read_text()
    rows = [ln for ln in _section(text, "Tools").splitlines() if ln.startswith("| `")]
    in_table = {name for row in rows for name in re.findall(r"`(\w+)`", row.split("|")[1])}
    assert len(tools) >= 20 and tools <= in_table, sorted(tools - in_table)
    resources = _section(text, "Tools").split("**Resources**", 1)[1].split("**Prompts**", 1)[0]
    for uri in uris:
        uri = uri.replace("{workspace}", "{id}")
        head, _, leaf = uri.rpartition("/")
        assert f"`{uri}`" in resources or (head in resources and f"`{leaf}`" in resources), uri
    assert "`tapas://memory`" in resources
    assert all(f"`{p}(" in text for p in prompts), prompts


def test_validate_plan_takes_the_plan_of_a_solve_result():
    row = next(ln for ln in README.read_text().splitlines() if ln.startswith("| `validate_plan` |"))
    assert "`result.plan`" in row


def test_relative_links_in_readme_and_docs_resolve():
    bad = []
    for page in [README, *sorted((REPO / "docs").glob("*.md"))]:
        prose = re.sub(r"`[^`\n]*`", "", re.sub(r"```.*?```", "", page.read_text(), flags=re.S))
        for link in re.findall(r"\]\(([^)\s]+)\)", prose):
            if re.match(r"[a-z]+:", link):
                continue
            path, _, anchor = link.partition("#")
            target = (page.parent / path).resolve() if path else page
            if target in PENDING and not target.exists():
                continue
            if not target.exists():
                bad.append(f"{page.name}: {link} (no such file)")
            elif anchor and anchor not in {_slug(h) for h in re.findall(r"^#+ (.*)$", target.read_text(), re.M)}:
                bad.append(f"{page.name}: {link} (no such heading)")
    assert not bad, bad


def test_the_solve_row_names_exactly_the_planner_table():
    """The README's planner values for `solve` are the planner table's names (plus `auto`), in its order:
    a planner added to or removed from planning/planners.py without the README fails here."""
    row = next(line for line in README.read_text(encoding="utf-8").splitlines() if line.startswith("| `solve` |"))
    listed = re.search(r"`planner\?` \(([^)]*)\)", row)
    assert listed, "the solve row lost its planner list"
    assert re.findall(r"`([^`]+)`", listed.group(1)) == ["auto", *NAMES]
