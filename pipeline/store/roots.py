"""Naming a dataset root and its units: root arguments (a local path or an fsspec URL), unit
keys, and the cache shared across runs."""

from __future__ import annotations

import os
from pathlib import Path

import fsspec

from homegrasp.schemas.layout import META_DIR

from .errors import InvalidKey, RootError

META = META_DIR
_SAFE = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")
# fsspec protocols that can be read but never written (a dataset root there is an error for a writer).
READ_ONLY_PROTOCOLS = {"http", "https", "github", "zip", "tar", "reference", "libarchive", "git", "data",
                       "jlab", "jupyter", "dbfs-ro", "hf-ro"}


def check_key(key: str) -> str:
    """``key`` itself, or ``InvalidKey`` when it is not ``[A-Za-z0-9._-]`` or starts with '.'."""
    if not key or set(key) - _SAFE or key.startswith("."):
        raise InvalidKey(key)
    return key


def default_cache_dir() -> Path:
    """Content-addressed cache shared across runs and datasets (CoACD decompositions, local
    copies of object-store units, ...)."""
    env = os.environ.get("HOMEGRASP_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "homegrasp"


def is_url(root: str | Path) -> bool:
    """``root`` names an fsspec URL other than a local file (``s3://b/p``, ``memory://x``)."""
    text = str(root)
    return "://" in text and not text.startswith(("file://", "local://"))


def parse_root(root: str | Path) -> str:
    """Validate a dataset-root argument: a local path or a fsspec URL of an installed backend.

    Returns it normalised (local: as given; URL: without a trailing '/'). A path that looks
    like a URL mangled into a local path (``s3:/bucket``, ``s3:bucket``) is an error rather
    than a local folder named ``s3:``.
    """
    text = str(root)
    if is_url(text):
        protocol = text.split("://", 1)[0]
        if protocol not in fsspec.available_protocols():
            raise RootError(f"{text}: unknown URL scheme {protocol!r} (fsspec knows: "
                            f"{', '.join(sorted(fsspec.available_protocols())[:12])}, ...)")
        try:
            fsspec.get_filesystem_class(protocol)
        except ImportError as exc:
            raise RootError(f"{text}: the {protocol}:// backend is not installed ({exc})") from None
        if not text.split("://", 1)[1].strip("/"):
            raise RootError(f"{text}: give a bucket (and optional prefix), e.g. {protocol}://bucket/prefix")
        return text.rstrip("/")
    if text.startswith("file://"):
        text = text[len("file://"):]
    first = Path(text).parts[0] if Path(text).parts else ""
    if first.endswith(":") and len(first) > 2:
        raise RootError(f"{root}: looks like a URL missing '//' (write {first}//bucket/prefix), not a local folder")
    return text
