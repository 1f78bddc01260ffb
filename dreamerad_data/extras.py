"""Optional packages and what installs them, in one table; ``require`` refuses a missing one before any work.

The error is an ``ImportError`` whose message is the one line the CLI prints (exit status 2):
``--backend ray needs the optional package 'ray': pip install 'dreamerad[ray]'``.
"""

from __future__ import annotations

import importlib.util

#: Import name of an optional package -> the extra of pyproject.toml that installs it (None: no extra has it,
#: the package itself is installed).
OPTIONAL_PACKAGES: dict[str, str | None] = {
    "torch": "models",
    "ray": "ray",
    "pyproj": "maps",
    "matplotlib": "viz",
    "foxglove_schemas_protobuf": "viz",
    "mcap_protobuf": "viz",
    "s3fs": "cloud",
    "gcsfs": "cloud",
    "adlfs": None,
}


class MissingPackageError(ImportError):
    """An optional package is not installed; the message names it and how to install it."""


def install_hint(package: str) -> str:
    """``pip install 'dreamerad[EXTRA]'`` for a package of an extra, else ``pip install PACKAGE``."""
    extra = OPTIONAL_PACKAGES.get(package)
    return f"pip install 'dreamerad[{extra}]'" if extra else f"pip install {package}"


def missing_package_message(package: str, purpose: str) -> str:
    """The one-line error: ``PURPOSE needs the optional package 'PACKAGE': pip install ...``."""
    return f"{purpose} needs the optional package '{package}': {install_hint(package)}"


def is_installed(package: str) -> bool:
    """True when ``package`` can be imported (found on the path; nothing is imported)."""
    try:
        return importlib.util.find_spec(package) is not None
    except (ImportError, ValueError):
        return False


def require(package: str, purpose: str) -> None:
    """MissingPackageError naming ``purpose`` (the flag or command that needs it) when ``package`` is missing."""
    if not is_installed(package):
        raise MissingPackageError(missing_package_message(package, purpose), name=package)


def require_filesystem(url: str, purpose: str) -> None:
    """MissingPackageError when the fsspec implementation of a protocol of ``url`` is missing (``s3://`` needs
    s3fs, ``gs://`` gcsfs, ...); an unknown protocol is left to fsspec's own error."""
    from fsspec.core import split_protocol
    from fsspec.registry import known_implementations

    for part in url.split("::"):
        protocol = split_protocol(part)[0]
        implementation = known_implementations.get(protocol or "")
        if implementation is not None:
            require(implementation["class"].split(".", 1)[0], purpose)
