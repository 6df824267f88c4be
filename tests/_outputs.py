"""Checks of written outputs shared by the kill tests: the files of a folder, and whether a file
is whole (it parses as what its name says)."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml
from PIL import Image

from slamstop.graph.files import read_graph
from slamstop.io.steplog import read_steps
from slamstop.io.tum import read_tum
from slamstop.stopping import OrderedRecords


def files(folder: Path) -> set[str]:
    """The folder's files (recursively), as paths relative to it."""
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


def check_parses(p: Path) -> None:
    """The file is whole: it parses as what its name says (an unknown kind fails)."""
    suffix = p.suffix
    if suffix in (".png", ".pgm"):
        with Image.open(p) as im:
            im.load()
    elif suffix == ".svg":
        ET.parse(p)
    elif suffix == ".yaml":
        assert yaml.safe_load(p.read_text()) is not None
    elif suffix == ".json":
        json.loads(p.read_text())
    elif suffix == ".g2o":
        read_graph(p)
    elif suffix == ".tum":
        read_tum(p)
    elif suffix == ".jsonl":
        read_steps(p, OrderedRecords())
    elif suffix == ".csv":
        rows = list(csv.reader(p.read_text().splitlines()))
        assert rows and all(len(r) == len(rows[0]) for r in rows), p
    elif suffix in (".md", ".tex"):
        text = p.read_text()
        assert text.endswith("\n") and ("|" in text if suffix == ".md" else "\\end{tabular}" in text), p
    else:
        raise AssertionError(f"unexpected file {p}")
