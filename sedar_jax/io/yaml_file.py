"""Read a user's YAML file into a mapping, or raise one clear :class:`InputError`."""

from __future__ import annotations

from pathlib import Path

import yaml

from sedar_jax.errors import InputError


def read_yaml_mapping(path: str | Path, what: str = "", allow_empty: bool = False) -> dict:
    """The top-level mapping of a YAML file.

    Args:
        path: the file.
        what: what the mapping should hold, for the message ("map_server keys").
        allow_empty: an empty file is ``{}`` instead of an error.

    Raises:
        InputError: missing or unreadable file, malformed YAML (with its line), or a
            top level that is not a mapping.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(path, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, "", f"cannot read file ({exc.__class__.__name__})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(path, "", f"malformed YAML{where}") from None
    if data is None and allow_empty:
        return {}
    if not isinstance(data, dict):
        suffix = f" of {what}" if what else ""
        raise InputError(path, "", f"expected a YAML mapping{suffix}")
    return data
