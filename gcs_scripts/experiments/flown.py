"""A controller's configuration as flown: the complete, validated fc configuration of one flight, its digest and
its file (``sitl-fc --config`` takes the file as is), so that ``metrics.json`` and every campaign row say exactly
which controller flew."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import TypeAdapter

from fc.config import FcConfig
from fc.config import load_config as load_fc_config
from gcs_scripts.experiments.cases import CaseBook
from sitl_common.config import merge

_FC = TypeAdapter(FcConfig)
DIGEST_CHARS = 16


def as_mapping(config: FcConfig) -> dict[str, Any]:
    """The configuration as plain YAML/JSON data (lists, not tuples)."""
    return _FC.dump_python(config, mode="json")


#: Keys (a section or ``section.field``) left out of the digest while at their defaults: options that are off by
#: default, so a configuration that does not use them digests the same whether or not fc knows them.
OPTIONAL_KEYS = ("hover_thrust", "attitude.feedforward_acceleration")


def digest(config: FcConfig) -> str:
    """The first ``DIGEST_CHARS`` hex digits of the SHA-256 of the configuration's canonical JSON (without the
    ``OPTIONAL_KEYS`` at their defaults)."""
    data = as_mapping(config)
    defaults = as_mapping(FcConfig())
    for key in OPTIONAL_KEYS:
        *parents, leaf = key.split(".")
        node, default = data, defaults
        for part in parents:
            node, default = node[part], default[part]
        if node[leaf] == default[leaf]:
            del node[leaf]
    blob = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:DIGEST_CHARS]


def flown_config(book: CaseBook, case: str, *, controller: str, fc_config: str | Path | None = None,
                 fc_overrides: dict[str, Any] | None = None) -> FcConfig:
    """The fc configuration that flies ``case`` with ``controller``: what every runner builds (the case's position
    gains, the controller's configuration, then ``fc_overrides``; over ``fc_config`` if given)."""
    overrides = book.controller_overrides(case, controller=controller)
    if fc_overrides:
        overrides = merge(overrides, dict(fc_overrides))
    return load_fc_config(fc_config, overrides=overrides)


def config_yaml(config: FcConfig, *, header: str = "") -> str:
    """The configuration as an fc YAML file (complete: every key), with ``header`` as leading comment lines."""
    lines = "".join(f"# {line}\n" for line in header.splitlines())
    return lines + yaml.safe_dump(as_mapping(config), sort_keys=False)


def write_config(config: FcConfig, directory: Path) -> dict[str, str]:
    """Write the configuration to ``directory/<digest>.yaml`` (once) and return ``{"digest", "file"}`` (the file
    relative to the directory's parent, as recorded beside the metrics)."""
    d = digest(config)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{d}.yaml"
    if not path.exists():
        path.write_text(config_yaml(config, header=f"fc configuration as flown, digest {d}"), encoding="utf-8")
    return {"digest": d, "file": f"{directory.name}/{path.name}"}
