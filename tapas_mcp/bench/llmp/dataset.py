"""The LLM+P data folder (:class:`Dataset`, either layout), where it comes from, and the split of a
problem's text into its initial-state and goal parts."""

from __future__ import annotations

import re
from pathlib import Path

from tapas_mcp import _data
from tapas_mcp.bench.common import BenchError
from tapas_mcp.planning.mapping.facts import facts_from_pddl

__all__ = ["DATA_HELP", "DOMAINS", "UPSTREAM_COMMIT", "UPSTREAM_REPO", "Dataset", "check_domains",
           "default_data_dir", "pid", "split_problem_text"]

#: the paper's seven domains (Table I), in its order: used to order reports, never to restrict --domains
DOMAINS = ("barman", "blocksworld", "floortile", "grippers", "storage", "termes", "tyreworld")

#: where the seven domains come from (LLM+P, Liu et al. 2023, arXiv:2304.11477)
UPSTREAM_REPO = "https://github.com/Cranial-XIX/llm-pddl"
UPSTREAM_COMMIT = "f5f897ccabfb19d5158e5a7ac4cb36517cd4c2e0"
DATA_HELP = (f"the LLM+P benchmark data (LLM+P by Liu et al., 2023) comes from {UPSTREAM_REPO} "
             f"(commit {UPSTREAM_COMMIT}, its domains/ folder): clone it and pass "
             "--data <clone>/domains (or set TAPAS_LLMP_DATA); any folder of domains in that layout works "
             "(<d>/domain.nl, domain.pddl, pNN.nl, pNN.pddl, p_example.nl, p_example.pddl), as does the "
             "layout with problems/ and example/ sub-folders")

_GOAL_SPLIT = re.compile(r"^\s*(your|the) goal is", re.IGNORECASE | re.MULTILINE)
_PROBLEM_FILE = re.compile(r"^p(\d+)\.pddl$")


def default_data_dir(configured: Path | None = None) -> Path:
    """``configured`` (the setting ``llmp_data``, ``$TAPAS_LLMP_DATA``), else ``../shared/benchmarks/llmp``
    beside the checkout.

    An installed wheel has no checkout (and does not ship the LLM+P data): there is no default then,
    and the error says to pass ``--data`` (not a path made up from the install folder)."""
    if configured:
        return Path(configured).expanduser()

    checkout = _data.checkout_root()
    if checkout is None:
        raise BenchError("no LLM+P benchmark data: this is an installed package, not a checkout, so there is "
                         "no default folder; pass --data DIR or set TAPAS_LLMP_DATA", hint=DATA_HELP)
    return (checkout.parent / "shared" / "benchmarks" / "llmp").resolve()


def split_problem_text(text: str) -> tuple[str, str]:
    """(initial-state text, goal text) of a ``pNN.nl``: the goal starts at "Your goal is".

    The initial-state generator gets the whole text (objects named only in the goal stay
    visible); the goal generator gets the goal part. Without the marker both get everything.
    """
    m = _GOAL_SPLIT.search(text)
    if not m:
        return text.strip(), text.strip()
    return text.strip(), text[m.start():].strip()


class Dataset:
    """The domains of one data folder in either LLM+P layout; domain names are the folder names.

    * upstream (``Cranial-XIX/llm-pddl``, ``domains/``): ``<d>/{domain.nl, domain.pddl, pNN.nl,
      pNN.pddl, p_example.nl, p_example.pddl}``;
    * our shared copy: ``<d>/{domain.nl, domain.pddl}``, ``<d>/problems/pNN.*``,
      ``<d>/example/p_example.*`` (and tyreworld's ``domain_validation.pddl``).

    A folder counts as a domain when it holds ``domain.nl``, ``domain.pddl`` and at least one
    ``pNN.pddl``. Duplicated problems and problems whose goal holds initially are computed from
    the files (:meth:`duplicate_of`, :meth:`goal_holds_initially`), not listed.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self._cache: dict[Path, str] = {}
        self._dups: dict[str, dict[int, int]] = {}
        found = []
        if self.root.is_dir():
            for d in sorted(p for p in self.root.iterdir() if p.is_dir()):
                if (d / "domain.nl").is_file() and (d / "domain.pddl").is_file() and self._problem_files(d.name):
                    found.append(d.name)
        if not found:
            why = "does not exist" if not self.root.exists() else "holds no domain folder"
            raise BenchError(f"no LLM+P benchmark data: {self.root} {why}", hint=DATA_HELP)
        self._domains = found

    def domain_names(self) -> list[str]:
        """The domains found (the paper's seven first, in its order, then the others by name)."""
        return sorted(self._domains, key=lambda d: (DOMAINS.index(d) if d in DOMAINS else len(DOMAINS), d))

    def _dir(self, d: str) -> Path:
        if d not in self._domains:
            raise BenchError(f"unknown domain {d!r} in {self.root}", hint="domains: " + ", ".join(self.domain_names()))
        return self.root / d

    def _problem_files(self, d: str) -> dict[int, Path]:
        base = self.root / d
        folder = base / "problems" if (base / "problems").is_dir() else base
        out = {}
        for p in folder.glob("p*.pddl"):
            m = _PROBLEM_FILE.match(p.name)
            if m:
                out[int(m.group(1))] = p
        return out

    def _read(self, path: Path) -> str:
        if path not in self._cache:
            try:
                self._cache[path] = path.read_text(encoding="utf-8")
            except OSError as exc:
                raise BenchError(f"cannot read benchmark file {path}: {exc}") from None
        return self._cache[path]

    def _example(self, d: str, suffix: str) -> Path:
        base = self._dir(d)
        sub = base / "example" / f"p_example.{suffix}"
        return sub if sub.is_file() else base / f"p_example.{suffix}"

    def domain_nl(self, d: str) -> str:
        return self._read(self._dir(d) / "domain.nl")

    def domain_pddl(self, d: str) -> str:
        return self._read(self._dir(d) / "domain.pddl")

    def validation_domain_pddl(self, d: str) -> str | None:
        p = self._dir(d) / "domain_validation.pddl"
        return self._read(p) if p.is_file() else None

    def problem_pddl(self, d: str, n: int) -> str:
        path = self._problem_files(self._dir(d).name).get(n)
        if path is None:
            raise BenchError(f"{d} has no problem p{n:02d}")
        return self._read(path)

    def problem_nl(self, d: str, n: int) -> str:
        return self._read(self._problem_files(self._dir(d).name)[n].with_suffix(".nl"))

    def has_example(self, d: str) -> bool:
        return self._example(d, "nl").is_file()

    def example_nl(self, d: str) -> str:
        return self._read(self._example(d, "nl"))

    def example_pddl(self, d: str) -> str:
        return self._read(self._example(d, "pddl"))

    def problems(self, d: str) -> list[int]:
        return sorted(self._problem_files(self._dir(d).name))

    def duplicate_of(self, d: str, n: int) -> int | None:
        """The lowest-numbered earlier problem with the same PDDL (the problem name aside) and NL."""
        if d not in self._dups:
            seen: dict[tuple[str, str], int] = {}
            dups: dict[int, int] = {}
            for k in self.problems(d):
                pddl = re.sub(r"\(\s*problem\s+[^\s()]+\s*\)", "(problem)", self.problem_pddl(d, k).lower())
                nl_path = self._problem_files(d)[k].with_suffix(".nl")
                nl = self._read(nl_path) if nl_path.is_file() else ""
                key = (" ".join(pddl.split()), " ".join(nl.split()))
                if key in seen:
                    dups[k] = seen[key]
                else:
                    seen[key] = k
            self._dups[d] = dups
        return self._dups[d].get(n)

    def goal_holds_initially(self, d: str, n: int) -> bool:
        """True when every goal atom is true initially and the goal is a plain conjunction of atoms."""
        text = self.problem_pddl(d, n)
        facts = facts_from_pddl(self.domain_pddl(d), text)
        goal_part = text.lower().split("(:goal", 1)[-1]
        if re.search(r"\((not|or|imply|exists|forall|[<>]=?|=)\s", goal_part.split("(:metric")[0]):
            return False
        init = {tuple(a) for a in facts.init}
        return all(tuple(a) in init for a in facts.goal)


def check_domains(data: Dataset, domains: list[str] | None) -> list[str]:
    """``domains`` (default: all of ``data``), refused when one is not a domain folder there."""
    if domains is None:
        return data.domain_names()
    bad = [d for d in domains if d not in data.domain_names()]
    if bad or not domains:
        raise BenchError(f"unknown domain(s): {', '.join(bad) or '(none given)'} (not a domain folder of {data.root})",
                         hint="domains: " + ", ".join(data.domain_names()))
    return domains


def pid(n: int) -> str:
    return f"p{n:02d}"
