"""The one YAML reader of the Python layer: data plus the line of every key, for error messages.

SYNOPSIS

    >>> import tempfile, pathlib
    >>> from eurocalib.io.yamlio import load_yaml_with_lines
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "t.yaml"
    >>> _ = p.write_text("%YAML:1.0\\ncam0:\\n  intrinsics: [1e-3, 2]\\n")
    >>> data, line_of = load_yaml_with_lines(p)
    >>> data["cam0"]["intrinsics"], line_of(["cam0", "intrinsics"]), line_of(["cam0", "nope"])
    ([0.001, 2], 3, 2)

Numbers are read as YAML 1.2 does ("1e-3" is a float; PyYAML's YAML 1.1 makes it a string).
OpenCV's "%YAML:1.0" first line, CRLF line ends and "!!opencv-matrix" tags are accepted, since
ASL-style files carry them. The sensor.yaml and target files that the solvers use are parsed by
the C++ core (eurocalib._core); this reader serves the JSON Schema checks, Kalibr camchains and
tolerance files.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from pathlib import Path

import yaml

from eurocalib.errors import InputError


class YamlError(InputError):
    """A YAML file that cannot be read or parsed: path, 1-based line (0 = whole file), problem."""

    def __init__(self, path, line: int, problem: str, expected: str):
        self.path, self.line, self.problem, self.expected = str(path), line, problem, expected
        where = f"{path}:{line}" if line else str(path)
        super().__init__(f"{where}: {problem} (expected {expected})")


class _Loader(yaml.SafeLoader):
    pass


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?|\.[0-9_]+(?:[eE][-+]?[0-9]+)?"
               r"|[0-9][0-9_]*[eE][-+]?[0-9]+|\.inf|\.Inf|\.INF|\.nan|\.NaN|\.NAN)$"),
    list("-+0123456789."),
)
_Loader.add_multi_constructor("tag:yaml.org,2002:opencv", lambda loader, suffix, node: loader.construct_mapping(node))


def load_yaml_with_lines(path) -> tuple[object, Callable[[Sequence], int]]:
    """(data, line_of): the document, and line_of(key_path) -> the 1-based line of that key
    (mapping keys by name, sequence items by index), or of the deepest prefix of it that exists.

    Raises YamlError (an InputError) naming the file and, for syntax errors, the line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace").replace("\r", "")
    except OSError as e:
        raise YamlError(path, 0, f"cannot read ({e.strerror})", "a readable file") from None
    text = re.sub(r"^%YAML.*$", "", text, count=1, flags=re.M)  # keeps the line numbers
    loader = None
    try:
        loader = _Loader(text)  # its reader already rejects control characters
        node = loader.get_single_node()
        data = loader.construct_document(node) if node is not None else None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        raise YamlError(path, mark.line + 1 if mark is not None else 0,
                        f"YAML syntax error: {getattr(e, 'problem', None) or str(e).splitlines()[0]}", "valid YAML") from None
    finally:
        if loader is not None:
            loader.dispose()

    def line_of(key_path) -> int:
        n = node
        line = (n.start_mark.line + 1) if n is not None else 0
        for key in key_path:
            if isinstance(n, yaml.MappingNode):
                match = [(k, v) for k, v in n.value if k.value == key]
                if not match:
                    return line
                k, n = match[0]
                line = k.start_mark.line + 1
            elif isinstance(n, yaml.SequenceNode) and isinstance(key, int) and 0 <= key < len(n.value):
                n = n.value[key]
                line = n.start_mark.line + 1
            else:
                return line
        return line

    return data, line_of
