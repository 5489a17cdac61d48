"""The bundled example library: generated once per library version, shared by every new session.

Clips come from `locomotion.synth.write_example_library`, are analysed once, and are kept
under `<examples dir>/<fingerprint>/` with a manifest. Sessions get hard links to the files,
so a newer library version can replace the folder without touching existing sessions.
"""
from __future__ import annotations

import json
import logging
import os
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path

from .library import BvhLimits, describe, library_fingerprint, named, read_bvh, synth
from .http.problems import ApiError

log = logging.getLogger("locomotion_service.examples")
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class ExampleClip:
    """One generated example: its file and its precomputed description."""

    name: str
    path: Path
    size: int
    info: dict
    analysis: dict


def _generate(folder: Path, limits: BvhLimits) -> list[dict]:
    paths = [Path(p) for p in synth().write_example_library(folder)]
    entries = []
    for path in paths:
        try:
            name = path.stem
            info, analysis = describe(named(read_bvh(path, limits), name))
        except (ApiError, ValueError) as error:
            log.warning("example %s left out: %s", path.name, error)
            path.unlink(missing_ok=True)
            continue
        entries.append({"name": name, "file": path.name, "size": path.stat().st_size,
                        "info": info, "analysis": analysis})
    return entries


def _read_manifest(folder: Path) -> list[ExampleClip]:
    entries = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    return [ExampleClip(e["name"], folder / e["file"], int(e["size"]), e["info"], e["analysis"])
            for e in entries if (folder / e["file"]).is_file()]


def ensure_examples(root: Path, limits: BvhLimits) -> list[ExampleClip]:
    """The example library for the current library version, generating it on first use.

    A failure to generate (synth missing or broken) is logged and gives an empty library:
    the service still serves uploads.
    """
    fingerprint = library_fingerprint()
    folder = root / fingerprint
    if (folder / MANIFEST).is_file():
        return _read_manifest(folder)
    root.mkdir(parents=True, exist_ok=True)
    staging = root / f".staging-{secrets.token_hex(4)}"
    staging.mkdir()
    try:
        entries = _generate(staging, limits)
        (staging / MANIFEST).write_text(json.dumps(entries), encoding="utf-8")
        try:
            os.rename(staging, folder)
        except OSError:  # another server generated it at the same time: use theirs
            if not (folder / MANIFEST).is_file():
                raise
    except Exception as error:  # the API must come up even when the examples cannot be made
        log.error("example library not available: %s: %s", type(error).__name__, error)
        return []
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    for old in root.iterdir():  # sessions keep hard links, so older versions can go
        if old.is_dir() and old.name != fingerprint and not old.name.startswith(".staging-"):
            shutil.rmtree(old, ignore_errors=True)
    log.info("example library generated: %d clips in %s", len(entries), folder)
    return _read_manifest(folder)


def adopt_examples(examples: list[ExampleClip], folder: Path) -> list[ExampleClip]:
    """Hard-link the examples into this server's own `folder`, so another server sharing the
    examples cache can replace its version without pulling files from under this one."""
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    adopted = []
    for example in examples:
        target = folder / example.path.name
        try:
            try:
                os.link(example.path, target)
            except OSError:
                shutil.copyfile(example.path, target)
        except OSError as error:
            log.warning("example %s left out: %s", example.name, error)
            continue
        adopted.append(ExampleClip(example.name, target, example.size, example.info, example.analysis))
    return adopted
