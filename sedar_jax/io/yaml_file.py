"""Read a user's YAML file into a mapping, or raise one clear :class:`InputError`.

PyYAML follows YAML 1.1, where ``1e-1`` or ``5E-2`` (no dot, or no sign in the exponent)
are strings; YAML 1.2, the C++ parser of ROS map_server and Python's own ``str(1e-17)``
all make them floats, so the loader here does too. A key given twice in one mapping is
an error rather than "the last one wins".
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from sedar_jax.errors import InputError

# YAML 1.2 core schema floats that YAML 1.1 misses: an exponent with no dot or no sign.
_FLOAT_1_2 = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, key: object, line: int) -> None:
        super().__init__(f"duplicate key {key!r}")
        self.key, self.line = key, line


class _Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 exponent floats and duplicate keys refused."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: the base class reports it
                break
            if duplicate:
                raise _DuplicateKey(key, key_node.start_mark.line + 1)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_2, list("-+0123456789."))


def parse_yaml(text: str) -> object:
    """``yaml.safe_load`` with the loader above (raises ``yaml.YAMLError``)."""
    return yaml.load(text, Loader=_Loader)


def read_yaml_mapping(path: str | Path, what: str = "", allow_empty: bool = False) -> dict:
    """The top-level mapping of a YAML file.

    Args:
        path: the file.
        what: what the mapping should hold, for the message ("map_server keys").
        allow_empty: an empty file is ``{}`` instead of an error.

    Raises:
        InputError: missing or unreadable file, malformed YAML (with its line), a key
            given twice, or a top level that is not a mapping.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(path, "", "file not found") from None
    except IsADirectoryError:
        raise InputError(path, "", "is a directory, not a file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, "", f"cannot read file ({exc.__class__.__name__})") from None
    try:
        data = parse_yaml(text)
    except _DuplicateKey as exc:
        raise InputError(path, str(exc.key), f"key given twice (again at line {exc.line})") from None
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
