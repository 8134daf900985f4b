"""Message definitions for bags, taken from the installed interface files (no rclpy).

A rosbag2 MCAP bag stores, per message type, a schema: the ``.msg`` text of the
type followed by the text of every type it depends on, each introduced by a line
of 80 ``=`` and ``MSG: pkg/Name`` (the ``ros2msg`` encoding rosbag2 writes), and
a RIHS01 type hash in ``metadata.yaml``.

:class:`MessageTypes` finds those texts the way rosbag2 does: the ``.msg`` files
installed under ``share/<pkg>/msg/`` of the ament prefixes (``AMENT_PREFIX_PATH``
and the running Python's prefix, where the ROS wheels install theirs), or, for
``bihap_msgs`` in a source checkout, ``<repo>/bihap_msgs/msg``. Hashes come from
the installed ``<Name>.json`` type descriptions when present, else from
``rosbags``' own RIHS01 computation. Types whose files cannot be found but that
``rosbags``' Jazzy typestore knows fall back to the typestore's text.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = ['MessageDefinitionError', 'MessageTypes', 'TypeInfo', 'split_type']

_SEPARATOR = '=' * 80
_PRIMITIVES = frozenset(
    {
        'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
        'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring', 'octet',
    }
)  # fmt: skip


class MessageDefinitionError(LookupError):
    """A message type's definition cannot be found or parsed."""


@dataclass(frozen=True)
class TypeInfo:
    """What a bag needs to know about one message type.

    Attributes:
        msgtype: full name, e.g. ``geometry_msgs/msg/PoseStamped``.
        msgdef: ``ros2msg`` schema text (the type and its dependencies).
        rihs01: type description hash ``RIHS01_<hex>``.
        source: where the top-level text came from (a file path or ``typestore``).
    """

    msgtype: str
    msgdef: str
    rihs01: str
    source: str


def split_type(msgtype: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Name`` (or ``pkg/Name``) into (pkg, 'msg', Name)."""
    parts = msgtype.split('/')
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], 'msg', parts[1]
    raise MessageDefinitionError(f'not a message type name: {msgtype!r}')


def _default_search_roots() -> list[Path]:
    roots: list[Path] = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            roots.append(Path(prefix) / 'share')
    roots.append(Path(sys.prefix) / 'share')
    return roots


def _source_tree_dirs() -> list[Path]:
    """``<repo>/<pkg>`` style roots when running from a source checkout."""
    here = Path(__file__).resolve()
    # <repo>/bihap_eval/bihap_eval/bags/message_types.py -> <repo>
    repo = here.parents[2]
    return [repo] if (repo / 'bihap_msgs' / 'msg').is_dir() else []


class MessageTypes:
    """A typestore (rosbags) plus the original interface texts and hashes.

    Args:
        search_roots: ``share`` directories to look for ``<pkg>/msg/<Name>.msg`` in;
            default: ``$AMENT_PREFIX_PATH/*/share`` then ``sys.prefix/share``.
        source_roots: roots holding ``<pkg>/msg/<Name>.msg`` source trees (checked
            after the installed ones); default: this repository when it is one.
        typestore: the base typestore; default ``Stores.ROS2_JAZZY``.
    """

    def __init__(
        self,
        *,
        search_roots: Iterable[Path | str] | None = None,
        source_roots: Iterable[Path | str] | None = None,
        typestore: Typestore | None = None,
    ) -> None:
        self.typestore: Typestore = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self._roots = [Path(p) for p in (search_roots if search_roots is not None else _default_search_roots())]
        self._src = [Path(p) for p in (source_roots if source_roots is not None else _source_tree_dirs())]
        self._text: dict[str, tuple[str, str]] = {}  # msgtype -> (text, source)
        self._info: dict[str, TypeInfo] = {}

    # ------------------------------------------------------------------ lookup
    def _find_file(self, msgtype: str, suffix: str) -> Path | None:
        pkg, sub, name = split_type(msgtype)
        for root in self._roots:
            p = root / pkg / sub / f'{name}{suffix}'
            if p.is_file():
                return p
        for root in self._src:
            p = root / pkg / sub / f'{name}{suffix}'
            if p.is_file():
                return p
        return None

    def _msg_text(self, msgtype: str) -> tuple[str, str] | None:
        if msgtype in self._text:
            return self._text[msgtype]
        path = self._find_file(msgtype, '.msg')
        if path is None:
            return None
        text = path.read_text(encoding='utf-8')
        self._text[msgtype] = (text, str(path))
        return self._text[msgtype]

    def _ensure_registered(self, msgtype: str, _seen: set[str] | None = None) -> None:
        """Make sure ``msgtype`` and its dependencies are in the typestore."""
        seen = set() if _seen is None else _seen
        if msgtype in seen:
            return
        seen.add(msgtype)
        if msgtype not in self.typestore.fielddefs:
            found = self._msg_text(msgtype)
            if found is None:
                raise MessageDefinitionError(
                    f'no definition for {msgtype}: not in the rosbags Jazzy typestore and no '
                    f'{"/".join(split_type(msgtype))}.msg under {[str(r) for r in self._roots + self._src]}'
                )
            try:
                types = get_types_from_msg(found[0], msgtype)
            except Exception as err:  # rosbags raises its own parse errors
                raise MessageDefinitionError(f'cannot parse {found[1]}: {err}') from err
            self.typestore.register(types)
        for dep in self.dependencies(msgtype, direct=True):
            self._ensure_registered(dep, seen)

    def dependencies(self, msgtype: str, *, direct: bool = False) -> list[str]:
        """Nested message types of ``msgtype`` in first-use order (depth first)."""
        _, fields = self.typestore.fielddefs[msgtype]
        direct_deps: list[str] = []
        for _, desc in fields:
            node = desc
            # rosbags field descriptors: (Nodetype.NAME, name) / (BASE, (t, n)) / (ARRAY|SEQUENCE, (inner, n))
            while isinstance(node, tuple) and node and isinstance(node[1], tuple) and node[0].name in (
                'ARRAY',
                'SEQUENCE',
            ):
                node = node[1][0]
            if node[0].name == 'NAME':
                dep = node[1]
                if dep not in direct_deps:
                    direct_deps.append(dep)
        if direct:
            return direct_deps
        out: list[str] = []

        def walk(t: str) -> None:
            for d in self.dependencies(t, direct=True):
                if d not in out:
                    out.append(d)
                    walk(d)

        walk(msgtype)
        return out

    def info(self, msgtype: str) -> TypeInfo:
        """Schema text and hash for ``msgtype`` (cached).

        Raises:
            MessageDefinitionError: the type is unknown.
        """
        if msgtype in self._info:
            return self._info[msgtype]
        split_type(msgtype)
        self._ensure_registered(msgtype)
        found = self._msg_text(msgtype)
        if found is None:
            msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            source = 'typestore'
        else:
            parts = [found[0].rstrip('\n')]
            for dep in self.dependencies(msgtype):
                dep_found = self._msg_text(dep)
                if dep_found is not None:
                    dep_text = dep_found[0].rstrip('\n')
                else:
                    # a dependency only the typestore knows: its generated text, first block only
                    dep_text = self.typestore.generate_msgdef(dep, ros_version=2)[0].split(_SEPARATOR)[0].rstrip('\n')
                pkg, _, name = split_type(dep)
                parts.append(f'{_SEPARATOR}\nMSG: {pkg}/{name}\n{dep_text}')
            msgdef = '\n'.join(parts) + '\n'
            source = found[1]
        rihs01 = self._installed_hash(msgtype) or self.typestore.hash_rihs01(msgtype)
        info = TypeInfo(msgtype=msgtype, msgdef=msgdef, rihs01=rihs01, source=source)
        self._info[msgtype] = info
        return info

    def _installed_hash(self, msgtype: str) -> str | None:
        path = self._find_file(msgtype, '.json')
        if path is None:
            return None
        try:
            data = json.loads(path.read_text(encoding='utf-8'))
            for entry in data.get('type_hashes', []):
                if entry.get('type_name') == msgtype:
                    return str(entry['hash_string'])
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return None

    def register_definition(self, msgtype: str, msgdef: str) -> None:
        """Register a type from a bag's own schema text (when not known already)."""
        if msgtype in self.typestore.fielddefs:
            return
        try:
            types = get_types_from_msg(msgdef, msgtype)
            self.typestore.register({k: v for k, v in types.items() if k not in self.typestore.fielddefs})
        except Exception as err:
            raise MessageDefinitionError(f'cannot parse the bag schema of {msgtype}: {err}') from err
