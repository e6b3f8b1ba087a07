"""Print a pip constraints file that pins every direct dependency at its declared floor.

`make test-lowest` installs the project under these constraints, so the test suite runs
against the oldest releases that ``pyproject.toml`` admits (pip's equivalent of uv's
``--resolution lowest-direct``): a floor that the code does not really support fails there.
Transitive dependencies are left free, as a user's resolver would leave them.

Usage: python tools/lowest_constraints.py [pyproject.toml] [extra ...]
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

# "name[extras]>=1.2,<2" -> name and the version after ">=".
_REQUIREMENT = re.compile(r"^\s*([A-Za-z0-9_.\-]+)(\[[^\]]*\])?\s*(.*)$")
_FLOOR = re.compile(r">=\s*([0-9][^,;\s]*)")


def floors(requirements: list[str]) -> dict[str, str]:
    """Map each requirement's name to its ``>=`` floor; a requirement without one is refused."""
    pinned = {}
    for requirement in requirements:
        match = _REQUIREMENT.match(requirement)
        if match is None:
            raise ValueError(f"cannot parse requirement {requirement!r}")
        name, _, spec = match.groups()
        floor = _FLOOR.search(spec.split(";")[0])
        if floor is None:
            raise ValueError(f"requirement {requirement!r} declares no '>=' floor to test")
        pinned[name.lower()] = floor.group(1)
    return pinned


def main(argv: list[str]) -> int:
    path = Path(argv[0]) if argv else Path("pyproject.toml")
    extras = argv[1:]
    project = tomllib.loads(path.read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in extras:
        requirements += project["optional-dependencies"][extra]
    for name, version in sorted(floors(requirements).items()):
        print(f"{name}=={version}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
