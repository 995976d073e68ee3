"""The project's dependency sets: the lock of an environment the suite passed in, and the floor of the bounds.

    python tools/requirements.py lock [--extras test] [--out requirements.lock]
        Writes the exact versions of every distribution ArtiSG needs (its requirements and theirs,
        transitively, as installed in the running environment) as a pip constraints file. Run it in the
        virtual environment of a green test run; `pip install -c requirements.lock -e .` reproduces it.
    python tools/requirements.py floor [--extras test]
        Prints the lower bound of each direct requirement as `name==version`, for
        `pip install -c <(python tools/requirements.py floor) -e ".[test]" && pytest`: the run that
        tests the floors pyproject.toml declares.
    python tools/requirements.py check [--lock requirements.lock]
        Exit 1, naming each, where the installed versions or the lock's lie outside pyproject.toml's bounds.

Needs `packaging` (a test extra) and Python 3.11+ (tomllib).
"""

from __future__ import annotations

import argparse
import importlib.metadata as metadata
import os
import platform
import sys
import tempfile
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent
PROJECT = "artisg"


def declared(extras: tuple[str, ...] = ()) -> list[Requirement]:
    """pyproject.toml's runtime requirements, and those of the named extras."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in extras:
        reqs += [Requirement(r) for r in project.get("optional-dependencies", {})[extra]]
    return reqs


def _applies(req: Requirement, extras: tuple[str, ...]) -> bool:
    if req.marker is None:
        return True
    envs = [{"extra": e} for e in extras] or [{"extra": ""}]
    return any(req.marker.evaluate(env) for env in envs)


def closure(roots: list[Requirement]) -> dict[str, str]:
    """Canonical name -> installed version of ``roots`` and everything they require, as installed now."""
    found: dict[str, str] = {}
    todo = [(r, tuple(sorted(r.extras))) for r in roots]
    while todo:
        req, extras = todo.pop()
        name = canonicalize_name(req.name)
        if name in found and not extras:
            continue
        try:
            dist = metadata.distribution(req.name)
        except metadata.PackageNotFoundError:
            sys.exit(f"requirements: {req.name} is required but not installed; install the project first")
        found[name] = dist.version
        for sub in dist.requires or []:
            sub_req = Requirement(sub)
            if _applies(sub_req, extras):
                todo.append((sub_req, tuple(sorted(sub_req.extras))))
    found.pop(canonicalize_name(PROJECT), None)
    return found


def write_lock(path: Path, extras: tuple[str, ...]) -> Path:
    versions = closure(declared(extras))
    header = [
        "# Exact versions of ArtiSG's dependencies in an environment whose test run passed.",
        f"# Written by: python tools/requirements.py lock{''.join(' --extras ' + e for e in extras)}",
        f"# Python {platform.python_version()} on {sys.platform}/{platform.machine()}.",
        "# Install exactly these: pip install -c requirements.lock -e \".[test]\"",
    ]
    text = "\n".join(header + [f"{n}=={v}" for n, v in sorted(versions.items())]) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)
    return path


def floors(extras: tuple[str, ...]) -> list[str]:
    """`name==lower` for each requirement with a >= or == bound."""
    out = []
    for req in declared(extras):
        lows = [s.version for s in req.specifier if s.operator in (">=", "==")]
        if lows:
            out.append(f"{req.name}=={max(lows, key=Version)}")
    return out


def read_lock(path: Path) -> dict[str, str]:
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[canonicalize_name(name)] = version
    return pins


def outside_bounds(versions: dict[str, str], extras: tuple[str, ...]) -> list[str]:
    """Each declared requirement whose version in ``versions`` is missing or outside its specifier."""
    bad = []
    for req in declared(extras):
        version = versions.get(canonicalize_name(req.name))
        if version is None:
            bad.append(f"{req.name}: not present")
        elif not req.specifier.contains(version, prereleases=True):
            bad.append(f"{req.name} {version} is outside {req.specifier}")
    return bad


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    verbs = parser.add_subparsers(dest="verb", required=True)
    lock = verbs.add_parser("lock")
    lock.add_argument("--extras", action="append", default=None)
    lock.add_argument("--out", type=Path, default=ROOT / "requirements.lock")
    floor = verbs.add_parser("floor")
    floor.add_argument("--extras", action="append", default=None)
    check = verbs.add_parser("check")
    check.add_argument("--lock", type=Path, default=ROOT / "requirements.lock")
    args = parser.parse_args(argv)
    extras = tuple(getattr(args, "extras", None) or ["test"])
    if args.verb == "lock":
        print(f"wrote {write_lock(args.out, extras)}")
    elif args.verb == "floor":
        print("\n".join(floors(extras)))
    else:
        installed = {canonicalize_name(r.name): metadata.version(r.name) for r in declared(extras)
                     if _installed(r.name)}
        bad = [f"installed {b}" for b in outside_bounds(installed, extras)]
        bad += [f"{args.lock.name}: {b}" for b in outside_bounds(read_lock(args.lock), extras)]
        for line in bad:
            print(line)
        return 1 if bad else 0
    return 0


def _installed(name: str) -> bool:
    try:
        metadata.version(name)
        return True
    except metadata.PackageNotFoundError:
        return False


if __name__ == "__main__":
    sys.exit(main())
