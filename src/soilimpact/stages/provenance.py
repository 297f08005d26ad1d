"""Provenance of a study's outputs: code version, package versions and the configuration.

``write_provenance`` writes ``{outdir}/provenance.txt``, which the Snakemake report shows
(rule ``provenance``): the packages the results depend on in ``pip freeze`` style, checked
against the pins of environment.txt, and the validated configuration the workflow ran with.
"""

from __future__ import annotations

import hashlib
import platform
import re
import sys
from collections.abc import Mapping
from importlib import metadata

import yaml

from soilimpact import code_version
from soilimpact.stages.atomic import atomic_write

#: What the numbers depend on (engine, files, tables, figures, the workflow and its report).
PACKAGES = ("numpy", "numba", "llvmlite", "h5py", "pandas", "matplotlib", "PyYAML",
            "jsonschema", "snakemake", "docutils", "Pygments", "Jinja2")


def package_versions(names=PACKAGES) -> dict[str, str | None]:
    """Installed version of each distribution (None if not installed)."""
    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def read_pins(path) -> dict[str, str]:
    """``name==version`` lines of a requirements file, keyed by the lower-case name."""
    pins = {}
    with open(path, encoding="utf-8") as handle:
        for line in handle:
            match = re.match(r"\s*([A-Za-z0-9_.\-]+)\s*==\s*([^\s#;]+)", line)
            if match:
                pins[match.group(1).lower()] = match.group(2)
    return pins


def provenance_text(config: Mapping, pins: Mapping[str, str] | None = None) -> str:
    versions = package_versions()
    lines = ["# Provenance of this study's outputs", "",
             f"soilimpact {code_version()}",
             f"Python {platform.python_version()} ({sys.implementation.name}), "
             f"{platform.platform()}",
             "", "## Package versions (pip freeze style)", ""]
    mismatches = []
    for name, version in versions.items():
        lines.append(f"{name}=={version}" if version else f"{name}  (not installed)")
        pinned = (pins or {}).get(name.lower())
        if pinned is not None and pinned != version:
            mismatches.append(f"{name}: installed {version}, environment.txt pins {pinned}")
    if pins is not None:
        lines += ["", "Against the pins of environment.txt: "
                  + ("all pinned packages match." if not mismatches else "MISMATCH")]
        lines += [f"  {m}" for m in mismatches]
    lines += ["", "## Configuration (validated, as the workflow ran with it)", "",
              yaml.safe_dump(dict(config), sort_keys=False, default_flow_style=False).rstrip()]
    return "\n".join(lines) + "\n"


def write_provenance(path, config: Mapping, pins_path=None) -> str:
    """Write provenance.txt (atomically); returns its text."""
    text = provenance_text(config, read_pins(pins_path) if pins_path else None)
    with atomic_write(path) as handle:
        handle.write(text)
    return text


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes (ties an output to the exact input it was made from)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
