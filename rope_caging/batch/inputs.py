"""Batch inputs: mesh files, bag files, directories of them and list files, each with its options.

A list file (``.txt`` / ``.lst`` / ``.list``) holds one input per line, optionally followed by
per-input options, e.g. ``quadknot.obj --units mm``, ``scan.ply --up 0 1 0 --set num_isovalues=30``
or ``run7.mcap --topics /camera/points``;
``#`` starts a comment, relative paths are relative to the list file.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from ..model.errors import InputError

MESH_SUFFIXES = {".ply", ".obj", ".stl", ".off", ".pcd", ".xyz", ".pts"}
BAG_SUFFIXES = {".mcap", ".db3"}
LIST_SUFFIXES = {".txt", ".lst", ".list"}
FAULTS = ("hang", "exit", "segfault", "raise")
FAULTS_ENV = "ROPE_CAGING_BATCH_FAULTS"


@dataclass
class InputItem:
    """One task of a batch: a mesh (or cloud) file or a bag, with its own options."""

    path: Path
    kind: str  # "mesh" | "bag"
    name: str = ""  # unique, file-system safe; the item's folder under DIR/items/
    units: str | None = None
    up: list[float] | None = None
    sets: dict[str, Any] = field(default_factory=dict)
    fill_holes: bool = False
    timeout: float | None = None  # [s] overrides the batch's --timeout
    topics: list[str] | None = None  # bags: the input topics to plan (default: all plannable)
    fault: str | None = None  # test hook (needs ROPE_CAGING_BATCH_FAULTS=1)

    def overrides(self) -> dict[str, Any]:
        """Parameter overrides of this input (flat dotted names)."""
        over = dict(self.sets)
        if self.units:
            over["mesh_units"] = self.units
        if self.up:
            over["up"] = list(self.up)
        if self.fill_holes:
            over["fill_holes"] = True
        return over


def _item_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="list entry", add_help=False, exit_on_error=False)
    p.add_argument("path")
    p.add_argument("--units", choices=("m", "cm", "mm", "in"))
    p.add_argument("--up", nargs=3, type=float)
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--fill-holes", action="store_true")
    p.add_argument("--timeout", type=float)
    p.add_argument("--topics", nargs="+")
    p.add_argument("--fault", choices=FAULTS)
    return p


def parse_set(items: Iterable[str]) -> dict[str, Any]:
    """``NAME=VALUE`` strings -> {name: YAML-parsed value}."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise InputError(f"--set expects NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


def is_bag(path: Path) -> bool:
    """A rosbag2: an .mcap / .db3 file, or a directory with metadata.yaml (a directory of loose
    .mcap files is an archive of single-file bags, one input each)."""
    if path.is_file():
        return path.suffix.lower() in BAG_SUFFIXES
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _from_list(path: Path, seen: set[Path]) -> list[InputItem]:
    parser = _item_parser()
    items: list[InputItem] = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            ns = parser.parse_args(shlex.split(line))
        except (argparse.ArgumentError, ValueError, SystemExit) as exc:
            raise InputError(f"{path}:{n}: cannot read the entry {line!r}: {exc}") from None
        p = Path(ns.path)
        if not p.is_absolute():
            p = path.parent / p
        found = expand([p], seen)
        for it in found:
            it.units, it.up, it.fill_holes = ns.units, ns.up, ns.fill_holes
            it.sets = parse_set(ns.set)
            it.timeout, it.fault, it.topics = ns.timeout, ns.fault, ns.topics
        items += found
    return items


def expand(paths: Iterable[str | Path], seen: set[Path] | None = None) -> list[InputItem]:
    """The inputs named by ``paths`` (files, bag directories, directories scanned recursively,
    list files), each once, in the order given (directories sorted). Raises InputError for a
    path that does not exist or is of no known kind."""
    seen = set() if seen is None else seen
    out: list[InputItem] = []

    def add(p: Path, kind: str) -> None:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            out.append(InputItem(p, kind))

    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise InputError(f"input {p} does not exist")
        if is_bag(p):
            add(p, "bag")
        elif p.is_dir():
            for root, dirs, files in os.walk(p):
                r = Path(root)
                bags = sorted(d for d in dirs if is_bag(r / d))
                for d in bags:
                    add(r / d, "bag")
                dirs[:] = sorted(d for d in dirs if d not in bags and not d.startswith("."))
                for f in sorted(files):
                    q = r / f
                    suf = q.suffix.lower()
                    if suf in MESH_SUFFIXES:
                        add(q, "mesh")
                    elif suf in BAG_SUFFIXES:
                        add(q, "bag")
        elif p.suffix.lower() in LIST_SUFFIXES:
            out += _from_list(p, seen)
        elif p.suffix.lower() in MESH_SUFFIXES:
            add(p, "mesh")
        else:
            raise InputError(f"input {p}: not a mesh ({', '.join(sorted(MESH_SUFFIXES))}), "
                             f"a bag ({', '.join(sorted(BAG_SUFFIXES))} or a rosbag2 directory), "
                             "a directory or a list file (.txt)")
    _name(out)
    return out


def _name(items: list[InputItem]) -> None:
    """Unique folder names: the file name, plus a hash of the full path where two collide."""
    counts: dict[str, int] = {}
    base = [re.sub(r"[^A-Za-z0-9._-]+", "_", it.path.name) or "input" for it in items]
    for b in base:
        counts[b] = counts.get(b, 0) + 1
    for it, b in zip(items, base):
        if counts[b] > 1:
            b = f"{b}-{hashlib.sha1(str(it.path.resolve()).encode()).hexdigest()[:8]}"
        it.name = b


def content_hash(path: Path) -> str:
    """SHA-256 of a file, or of a directory's files (relative names and contents)."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(q for q in path.rglob("*") if q.is_file())
    for f in files:
        h.update(str(f.relative_to(path) if f != path else f.name).encode() + b"\0")
        with open(f, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def fingerprint(item: InputItem, params: dict[str, Any], grasps: bool, version: str) -> str:
    """What decides an input's result: its content, its effective parameters, the code version."""
    doc = {"content": content_hash(item.path), "kind": item.kind, "params": params,
           "grasps": grasps, "fault": item.fault, "topics": item.topics, "version": version}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()
