"""An import-linter contract type of our own: no module imports itself through other modules.

import-linter's `acyclic_siblings` judges whole subpackages (arm, gaze, memory, perception are
siblings that may share one way and the other, e.g. perception reads memory's particle filter
and memory perception's observation model); this one judges modules, which is what a circle
hidden by an import inside a function is. Registered in pyproject.toml ([tool.importlinter]
contract_types) and run by `lint-imports` from the repository's root (tests/architecture/test_layers.py).
"""
from __future__ import annotations

from typing import Any

from grimp import ImportGraph
from importlinter.application import output
from importlinter.domain import fields
from importlinter.domain.contract import Contract, ContractCheck


SHOWN = 10            # circles printed when the contract is broken


class AcyclicModulesContract(Contract):
    """No chain of imports (inside functions too) leads from a module back to itself.

    Options: `packages`, the root packages whose modules are checked."""
    type_name = "acyclic_modules"

    packages = fields.ListField(subfield=fields.StringField())

    def check(self, graph: ImportGraph, verbose: bool, **kwargs: Any) -> ContractCheck:
        mine = sorted(m for m in graph.modules if m.split(".")[0] in self.packages)  # type: ignore
        circles, seen = [], set()
        for m in mine:
            for i in sorted(graph.find_modules_directly_imported_by(m)):
                if i.split(".")[0] not in self.packages or (i, m) in seen:  # type: ignore
                    continue
                back = graph.find_shortest_chain(importer=i, imported=m)
                if back:
                    circle = [m, *back]
                    seen.update(zip(circle, circle[1:]))
                    circles.append(circle)
        return ContractCheck(kept=not circles, warnings=[], metadata={"circles": circles})

    def render_broken_contract(self, check: ContractCheck) -> None:
        circles = check.metadata["circles"]
        for circle in circles[:SHOWN]:
            output.print_error(" -> ".join(circle))
            output.new_line()
        if len(circles) > SHOWN:
            output.print_error(f"(and {len(circles) - SHOWN} more)")
