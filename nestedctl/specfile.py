"""Reading a spec file: a regular UTF-8 file of YAML, read safely.

:func:`read_yaml` reads a spec file's mapping, :func:`load_yaml` parses YAML text with
:class:`_Loader` (PyYAML's safe loader, which also reads ``1e-3`` as a number), refusing what a
reader of the spec would take for something else: keys given twice, YAML 1.1 numbers (octal
``0777``, sexagesimal ``1:30``, ``1_3``), control characters (a NUL byte), documents that expand
through aliases beyond :data:`MAX_YAML_NODES` nodes or refer to themselves. Every problem is a
:class:`nestedctl.errors.ConfigError` naming the file, the key and the line.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from nestedctl.errors import ConfigError
from nestedctl.files import read_text

#: A YAML document may expand (through aliases) to at most this many nodes ("billion laughs").
MAX_YAML_NODES = 1_000_000


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, also reading ``1e-3`` and ``1.0e4`` as numbers (YAML 1.2 does; 1.1 reads
    them as strings, a classic trap for step sizes and stiffnesses)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)



def _expanded_nodes(root: yaml.Node) -> int | None:
    """How many nodes the document has once every alias is expanded, without expanding it
    (each node's count is memoized); ``None`` if an alias refers to a node that contains it."""
    size: dict[int, int] = {}
    visiting: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]

    def children(node: yaml.Node) -> list[yaml.Node]:
        if isinstance(node, yaml.SequenceNode):
            return list(node.value)
        if isinstance(node, yaml.MappingNode):
            return [n for pair in node.value for n in pair]
        return []

    while stack:
        node, finished = stack.pop()
        nid = id(node)
        if finished:
            size[nid] = min(1 + sum(size[id(c)] for c in children(node)), MAX_YAML_NODES + 1)
            visiting.discard(nid)
            continue
        if nid in size:
            continue
        if nid in visiting:
            return None
        visiting.add(nid)
        stack.append((node, True))
        stack.extend((c, False) for c in children(node) if id(c) not in size)
    return size[id(root)]


#: YAML 1.1 number forms that YAML 1.2 (and most readers of a spec) take for something else:
#: ``0777`` is octal 511 (1.2: 777), ``1:30`` sexagesimal 90, ``1_3`` 13, ``0b101`` binary 5.
_YAML11_NUMBERS = (
    ("octal", re.compile(r"^[-+]?0[0-7_]+$")),
    ("binary", re.compile(r"^[-+]?0b[0-1_]+$")),
    ("sexagesimal", re.compile(r"^[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?$")),
    ("digit-separated", re.compile(r"^[^_]+_")),  # (the scalar is already known to be a number)
)
_NUMBER_TAGS = ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")


def _key_text(node: yaml.Node) -> str:
    return str(node.value) if isinstance(node, yaml.ScalarNode) else f"<{type(node).__name__}>"


def _ambiguities(loader: _Loader, root: yaml.Node, where: str) -> list[str]:
    """Keys given twice in one mapping (YAML keeps the last silently) and plain scalars read as YAML 1.1
    numbers that YAML 1.2 reads otherwise, one line each (in the file's order) with the key path and line."""
    problems: list[tuple[int, str]] = []
    seen: set[int] = set()
    stack: list[tuple[yaml.Node, str]] = [(root, "")]
    while stack:
        node, path = stack.pop()
        if id(node) in seen:  # an alias: checked where it was defined
            continue
        seen.add(id(node))
        line = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            first: dict[str, tuple[int, int]] = {}
            for key, value in node.value:
                name = _key_text(key)
                sub = f"{path}.{name}" if path else name
                at = (key.start_mark.line + 1, key.start_mark.column + 1)
                if name in first and name != "<<":
                    (l0, c0), (l1, c1) = first[name], at
                    lines = f"lines {l0} and {l1}" if l0 != l1 else f"line {l0}, columns {c0} and {c1}"
                    problems.append((l1, f"{where}: {sub}: given twice ({lines}); YAML would keep the last "
                                         "silently; give it once"))
                first.setdefault(name, at)
                stack.append((value, sub))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((item, f"{path}[{i}]") for i, item in enumerate(node.value))
        elif isinstance(node, yaml.ScalarNode) and node.style is None and node.tag in _NUMBER_TAGS:
            text = str(node.value)
            kind = next((k for k, pattern in _YAML11_NUMBERS if pattern.match(text)), None)
            if kind is not None:
                value = loader.construct_object(node)
                shown = f"{value:g}" if isinstance(value, float) else str(value)
                problems.append((line, f"{where}: {path or 'the document'}: {text!r} is a YAML 1.1 {kind} number "
                                       f"({shown}); write {shown} or quote it (line {line})"))
    return [text for _, text in sorted(problems, key=lambda p: p[0])]


def load_yaml(text: str, where: str) -> Any:
    """Parse YAML with :class:`_Loader`, refusing documents that expand (through aliases) beyond
    :data:`MAX_YAML_NODES` nodes or refer to themselves, keys given twice and YAML 1.1 numbers
    (octal ``0777``, sexagesimal ``1:30``, ``1_3``) that a YAML 1.2 reader takes for other values."""
    loader: _Loader | None = None
    try:
        loader = _Loader(text)  # the reader refuses control characters (a NUL byte) here
        node = loader.get_single_node()
        if node is None:
            return None
        n = _expanded_nodes(node)
        if n is None:
            raise ConfigError(f"{where}: a YAML alias refers to a node that contains it (a recursive document)")
        if n > MAX_YAML_NODES:
            raise ConfigError(f"{where}: the document expands (through YAML aliases) to more than "
                              f"{MAX_YAML_NODES:,} values, more than a spec may hold")
        problems = _ambiguities(loader, node, where)
        if problems:
            raise ConfigError(problems)
        return loader.construct_document(node)
    except yaml.reader.ReaderError as exc:
        raise ConfigError(f"{where}: not valid YAML (position {exc.position}): unacceptable character "
                          f"#x{exc.character if isinstance(exc.character, int) else ord(exc.character):04x}: "
                          f"{exc.reason}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{where}: not valid YAML{at}: {problem}") from None
    except RecursionError:
        raise ConfigError(f"{where}: the YAML is nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_yaml(path: str | Path) -> dict[str, Any]:
    """A spec file's mapping: a regular UTF-8 file of at most 10 MB whose YAML expands (through
    aliases) to at most :data:`MAX_YAML_NODES` nodes; :class:`ConfigError` otherwise."""
    p = Path(path)
    where = str(p)
    data = load_yaml(read_text(p, where), where)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: the top level must be a mapping of sections, got {type(data).__name__}")
    return data
