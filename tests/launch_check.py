r"""Static checks of ``<pkg>/launch/*.launch.py`` files (``launch`` is not installable here).

For every ``Node(package=..., executable=..., name=..., parameters=[...])`` in a
launch file, :func:`check_launch_file` verifies, without running launch:

* the file parses, and defines ``generate_launch_description``;
* the executable is in the package's ``console_scripts`` and the ament index resolves
  ``<prefix>/lib/<pkg>/<exe>`` (what ``ros2 run`` / launch_ros run);
* the launch file and every ``config/*.yaml`` it names are installed to
  ``share/<pkg>/`` (``get_package_share_directory``);
* each such YAML has one ``<node name or /**>: ros__parameters:`` section, and every
  parameter in it -- and in inline ``{name: value}`` dicts of ``parameters=`` -- is one
  the node declares, with the declared type (a YAML ``1`` for a double parameter
  would make rclpy refuse to start the node).

What a node declares is found in its module's source: ``declare_parameter("name", default)``
calls with a literal name, and calls inside a ``for`` loop over a module-level
collection (``for name, spec in PARAMETERS.items(): self.declare_parameter(name, ...)``),
evaluated as a comprehension in the imported module's namespace (nothing is
constructed; no node runs), and ``declare_parameters(self, TABLE)`` (bihap_common.params) with
a table of ``Param``\ s evaluable in the module's namespace. A module may also list its names in
``DECLARED_PARAMETERS``. ``use_sim_time`` is declared by rclpy on every node.
"""
from __future__ import annotations

import ast
import importlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

RCLPY_DECLARED = {"use_sim_time": False}
_UNKNOWN = object()


@dataclass
class NodeSpec:
    """One ``Node(...)`` action found in a launch file."""

    package: str | None
    executable: str | None
    name: str | None
    yaml_files: list[str] = field(default_factory=list)  #: file names of config YAMLs
    inline_params: dict[str, Any] = field(default_factory=dict)  #: literal {name: value}
    lineno: int = 0


@dataclass
class Declared:
    """Parameters a node module declares: name -> default (``_UNKNOWN`` if not evaluable)."""

    params: dict[str, Any]
    unresolved: list[str]  #: 'line N: expr' of declarations whose name could not be found


# ------------------------------------------------------------------ launch parsing
def _const_str(node: ast.AST | None) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def parse_launch_file(path: Path) -> tuple[list[NodeSpec], list[str]]:
    """The Node actions of a launch file, and problems found while reading it."""
    problems: list[str] = []
    tree = ast.parse(path.read_text(), filename=str(path))
    if not any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
               for n in tree.body):
        problems.append(f"{path.name}: no generate_launch_description()")
    yaml_names = sorted({n.value.rsplit("/", 1)[-1] for n in ast.walk(tree)
                         if isinstance(n, ast.Constant) and isinstance(n.value, str)
                         and n.value.endswith((".yaml", ".yml"))})
    specs: list[NodeSpec] = []
    for call in ast.walk(tree):
        if not isinstance(call, ast.Call):
            continue
        fname = call.func.attr if isinstance(call.func, ast.Attribute) else getattr(call.func, "id", None)
        if fname != "Node":
            continue
        kw = {k.arg: k.value for k in call.keywords if k.arg}
        spec = NodeSpec(_const_str(kw.get("package")), _const_str(kw.get("executable")),
                        _const_str(kw.get("name")), lineno=call.lineno)
        if spec.package is None or spec.executable is None:
            problems.append(f"{path.name}:{call.lineno}: Node() needs literal package= and executable=")
        params = kw.get("parameters")
        if isinstance(params, (ast.List, ast.Tuple)):
            for item in params.elts:
                if isinstance(item, ast.Dict):
                    for k, v in zip(item.keys, item.values):
                        key = _const_str(k)
                        if key is None:
                            problems.append(f"{path.name}:{call.lineno}: non-literal parameter name")
                            continue
                        try:
                            spec.inline_params[key] = ast.literal_eval(v)
                        except ValueError:
                            spec.inline_params[key] = _UNKNOWN  # e.g. LaunchConfiguration(...)
        spec.yaml_files = list(yaml_names)
        specs.append(spec)
    if not specs:
        problems.append(f"{path.name}: no Node(...) action")
    return specs, problems


# ------------------------------------------------------------ setup.py entry points
def console_scripts(setup_py: Path) -> dict[str, str]:
    """``{executable: "module:function"}`` from a setup.py's console_scripts literal."""
    tree = ast.parse(setup_py.read_text(), filename=str(setup_py))
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if _const_str(k) == "console_scripts" and isinstance(v, (ast.List, ast.Tuple)):
                    out = {}
                    for e in v.elts:
                        text = _const_str(e)
                        if text and "=" in text:
                            exe, target = (s.strip() for s in text.split("=", 1))
                            out[exe] = target
                    return out
    return {}


# ------------------------------------------------------------ declared parameters
def _call_name(call: ast.Call) -> str | None:
    f = call.func
    return f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)


def _eval(expr: str, namespace: dict[str, Any]) -> Any:
    return eval(compile(expr, "<declared-parameters>", "eval"), dict(namespace))  # noqa: S307


def declared_parameters(module_name: str, module_path: Path) -> Declared:
    """What the node module declares (see the module docstring for how)."""
    source = module_path.read_text()
    tree = ast.parse(source, filename=str(module_path))
    module = importlib.import_module(module_name)
    namespace = vars(module)
    params: dict[str, Any] = dict(RCLPY_DECLARED)
    unresolved: list[str] = []
    if hasattr(module, "DECLARED_PARAMETERS"):
        for name in module.DECLARED_PARAMETERS:
            params.setdefault(str(name), _UNKNOWN)

    parents: dict[ast.AST, ast.AST] = {}
    for parent in ast.walk(tree):
        for child in ast.iter_child_nodes(parent):
            parents[child] = parent

    def enclosing_for(node: ast.AST) -> ast.For | None:
        """The innermost ``for`` around ``node`` within the same function."""
        while node in parents:
            node = parents[node]
            if isinstance(node, ast.For):
                return node
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                return None
        return None

    def default_of(call: ast.Call) -> Any:
        if len(call.args) < 2:
            kw = {k.arg: k.value for k in call.keywords}
            node = kw.get("value")
            if node is None:
                return _UNKNOWN
        else:
            node = call.args[1]
        try:
            return ast.literal_eval(node)
        except ValueError:
            try:
                return _eval(ast.get_source_segment(source, node) or "", namespace)
            except Exception:  # noqa: BLE001 - a default we cannot evaluate is just unknown
                return _UNKNOWN

    for call in ast.walk(tree):
        if not isinstance(call, ast.Call):
            continue
        cname = _call_name(call)
        if cname == "declare_parameter" and call.args:
            literal = _const_str(call.args[0])
            if literal is not None:
                params[literal] = default_of(call)
                continue
            loop = enclosing_for(call)
            arg = ast.get_source_segment(source, call.args[0])
            if loop is not None and arg:
                target = ast.get_source_segment(source, loop.target)
                iterable = ast.get_source_segment(source, loop.iter)
                dflt = ast.get_source_segment(source, call.args[1]) if len(call.args) > 1 else "None"
                try:
                    names = _eval(f"[({arg}) for {target} in ({iterable})]", namespace)
                except Exception:  # noqa: BLE001
                    names = None
                if names is not None:
                    try:
                        defaults = _eval(f"[({dflt}) for {target} in ({iterable})]", namespace)
                    except Exception:  # noqa: BLE001
                        defaults = [_UNKNOWN] * len(names)
                    for n, d in zip(names, defaults):
                        params[str(n)] = d
                    continue
            unresolved.append(f"line {call.lineno}: declare_parameter({arg}, ...)")
        elif cname == "declare_parameters":
            unresolved_here = True
            if len(call.args) >= 2 and isinstance(call.args[1], (ast.List, ast.Tuple)):
                unresolved_here = False
                for e in call.args[1].elts:
                    if isinstance(e, ast.Tuple) and e.elts and _const_str(e.elts[0]):
                        try:
                            d = ast.literal_eval(e.elts[1]) if len(e.elts) > 1 else _UNKNOWN
                        except ValueError:
                            d = _UNKNOWN
                        params[_const_str(e.elts[0])] = d
                    else:
                        unresolved_here = True
            elif len(call.args) >= 2:  # bihap_common.params.declare_parameters(node, TABLE of Params)
                try:
                    table = _eval(ast.unparse(call.args[1]), namespace)
                    params.update({str(prm.name): prm.default for prm in table})
                    unresolved_here = False
                except Exception:  # noqa: BLE001
                    pass
            if unresolved_here:
                unresolved.append(f"line {call.lineno}: declare_parameters(...)")
    return Declared(params, unresolved)


# ------------------------------------------------------------------------- types
def ros_type(value: Any) -> str | None:
    """The ROS parameter type a Python/YAML value makes (None: unknown)."""
    if value is _UNKNOWN or value is None:
        return None
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        if not value:
            return None  # an empty list takes the declared type
        inner = {ros_type(v) for v in value}
        return f"{inner.pop()}_array" if len(inner) == 1 and None not in inner else "mixed_array"
    if isinstance(value, (bytes, bytearray)):
        return "byte_array"
    return None


def type_problem(name: str, declared: Any, given: Any) -> str | None:
    """A message when ``given`` cannot set a parameter declared with default ``declared``."""
    want, got = ros_type(declared), ros_type(given)
    if want is None or got is None or want == got:
        return None
    if isinstance(given, float) and math.isnan(given) and want == "double":
        return None
    return f"parameter {name!r} is declared {want} but the value {given!r} is {got}"


# ------------------------------------------------------------------- whole check
def check_launch_file(launch_path: Path, package_dir: Path) -> list[str]:
    """All problems of one launch file (empty list: fine). Needs the workspace sourced."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    specs, problems = parse_launch_file(launch_path)
    package = package_dir.name
    try:
        share = Path(get_package_share_directory(package))
    except Exception as exc:  # noqa: BLE001
        return problems + [f"package {package} not in the ament index: {exc}"]
    if not (share / "launch" / launch_path.name).exists():
        problems.append(f"{launch_path.name} is not installed to {share / 'launch'} (setup.py data_files)")
    scripts_cache: dict[str, dict[str, str]] = {}
    for spec in specs:
        if spec.package is None or spec.executable is None:
            continue
        where = f"{launch_path.name}:{spec.lineno}"
        pkg_dir = package_dir.parent / spec.package
        if spec.package not in scripts_cache:
            setup_py = pkg_dir / "setup.py"
            scripts_cache[spec.package] = console_scripts(setup_py) if setup_py.exists() else {}
        target = scripts_cache[spec.package].get(spec.executable)
        if target is None:
            problems.append(f"{where}: {spec.package} has no console_script {spec.executable!r}")
            continue
        try:
            exe = Path(get_package_prefix(spec.package)) / "lib" / spec.package / spec.executable
        except Exception as exc:  # noqa: BLE001
            problems.append(f"{where}: package {spec.package} not in the ament index: {exc}")
            continue
        if not exe.is_file():
            problems.append(f"{where}: ament index does not resolve {exe}")
        module_name = target.split(":", 1)[0]
        module_path = pkg_dir / (module_name.replace(".", "/") + ".py")
        if not module_path.exists():
            problems.append(f"NOT IMPLEMENTED: {module_name} ({module_path}) does not exist yet")
            continue
        declared = declared_parameters(module_name, module_path)
        given: dict[str, tuple[Any, str]] = {}
        for yname in spec.yaml_files:
            src_yaml = pkg_dir / "config" / yname
            if not src_yaml.exists():
                problems.append(f"{where}: names {yname} but {src_yaml} does not exist")
                continue
            if not (Path(get_package_share_directory(spec.package)) / "config" / yname).exists():
                problems.append(f"{where}: {yname} is not installed to share/{spec.package}/config")
            doc = yaml.safe_load(src_yaml.read_text()) or {}
            node_keys = [k for k in doc if isinstance(doc[k], dict) and "ros__parameters" in doc[k]]
            wanted = {spec.name or spec.executable, "/**", f"/{spec.name or spec.executable}"}
            keys = [k for k in node_keys if k in wanted]
            if not keys:
                problems.append(f"{yname}: no '{spec.name}:' or '/**:' section with ros__parameters "
                                f"(has {list(doc)})")
            for key in keys:
                for pname, value in (doc[key]["ros__parameters"] or {}).items():
                    given[pname] = (value, yname)
        for pname, value in spec.inline_params.items():
            given[pname] = (value, "launch file")
        for pname, (value, origin) in sorted(given.items()):
            if pname not in declared.params:
                hint = (f" (could not evaluate: {'; '.join(declared.unresolved)}: declare names from a "
                        "module-level constant or list them in DECLARED_PARAMETERS)"
                        if declared.unresolved else "")
                problems.append(f"{origin}: {spec.executable} does not declare parameter {pname!r}{hint}")
                continue
            if value is not _UNKNOWN:
                msg = type_problem(pname, declared.params[pname], value)
                if msg:
                    problems.append(f"{origin}: {msg}")
    return problems
