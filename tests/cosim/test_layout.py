"""The package's shape (issue [wiring]): no import circle anywhere in ``cosim`` (type-checking
imports included), ``controllers`` never imports ``cosim``, and observers get a RunInfo and
StepViews, never the master."""

from __future__ import annotations

import ast
from pathlib import Path

from cosim.master import Master
from cosim.scenario import load_scenario
from cosim.signals import RunInfo, SafetyFigures

ROOT = Path(__file__).resolve().parents[2]


def _imports(package: str) -> dict[str, set[str]]:
    """module -> the modules of ``package`` it imports (anywhere in it, lazily or not)."""
    folder = ROOT / package
    modules = {}
    for path in folder.rglob("*.py"):
        parts = (package, *path.relative_to(folder).with_suffix("").parts)
        modules[".".join(p for p in parts if p != "__init__")] = path
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        here = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = here.split(".")[: len(here.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                targets = [base, *(f"{base}.{a.name}" for a in node.names)]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            graph[name] |= {t for t in targets if t in modules and t != name}
    return graph


def test_no_import_circle_in_cosim() -> None:
    graph = _imports("cosim")
    state: dict[str, int] = {}  # 1 on the path, 2 done
    cycles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append(path[path.index(n):] + [n])
            elif n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert cycles == []


def test_controllers_never_import_cosim_fmpy_or_mcap() -> None:
    for path in (ROOT / "controllers").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])  # fmt: skip
            for name in names:
                assert name.split(".")[0] not in {"cosim", "fmpy", "mcap", "foxglove"}, path


class Watcher:
    def start(self, info) -> None:
        self.info = info
        self.views = []

    def observe(self, view) -> None:
        self.views.append(view)

    def finish(self, result) -> None:
        self.result = result


def test_observers_get_a_run_info_and_step_views_not_the_master() -> None:
    s = load_scenario(ROOT / "scenarios" / "quick.toml", ["run.end_s=10", "record.enabled=false"])
    watcher = Watcher()
    result = Master(s, [watcher]).run()
    info = watcher.info
    assert isinstance(info, RunInfo) and not isinstance(info, Master)
    assert info.n == 3 and info.kind == "unicycle" and info.fmu["fmu"] == "UnicycleChute.fmu"
    assert info.model.sink_open_mps > 0 and info.end_ns == 10 * 10**9
    assert all(isinstance(v.safety, SafetyFigures) for v in watcher.views)
    assert watcher.views[-1].safety.collisions == result.metrics["collisions"]
    assert watcher.result.end_ns == watcher.views[-1].t_ns
