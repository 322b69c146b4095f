"""MkDocs hooks (mkdocs.yml ``hooks:``), run by ``make docs`` at build time.

- ``config.md``: the configuration reference, generated from ``conf/`` and the typed schemas
  (``hopper_rl/schema.py``): every config group, every option, every key with its type, its default
  and the comment beside it. A file that names its schema must set exactly the schema's keys, or the
  build fails: the page cannot drift from the YAML or the schemas.
- The repository's own result pages, added under their repository paths (``experiments/``,
  ``benchmarks/results/``, ``checkpoints/README.md``, ``analysis/README.md``) with the figures and
  files they link to: they stay where they are in the repository and their relative links work in
  both places. A link from one of them to the top-level README goes to the site's home page, one
  to ``../docs/PAGE.md`` to that page.

Nothing is written into ``docs/``: the generated and added files exist only in the build.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path
from typing import Any

import yaml
from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parent.parent
CONF = ROOT / "conf"

# Repository folders (and files) served under their own paths; only these kinds of files.
INCLUDED = ["experiments", "benchmarks/results", "checkpoints/README.md", "analysis/README.md"]
SUFFIXES = {".md", ".png", ".csv", ".json", ".jsonl", ".txt", ".py", ".log", ".sh"}
# Links from the included pages to repository files that are not served: where they go instead.
REDIRECTS = {"README.md": "index.md"}

ENTRY_POINTS = {  # conf/<name>.yaml -> the command that reads it (hydra.main's config_name)
    "config": "python -m hopper_rl.run",
    "plan": "python -m hopper_rl.plan",
    "evaluate": "python -m hopper_rl.evaluate",
    "closed_loop": "python -m hopper_rl.closed_loop",
    "pretrain": "python -m hopper_rl.pretrain",
    "sites": "python -m hopper_rl.sites",
    "search": "python -m hopper_rl.search",
}
GROUP_HOW = {  # how a group's option is chosen on the command line
    "exp": "+exp=NAME",
    "preset": "+preset=NAME (agent=tabular pulls in preset tabular)",
    "agent/torchrl": "pulled in by every agent/*.yaml as agent.torchrl",
}

_KEY = re.compile(r"^(?P<indent> *)(?P<key>[A-Za-z_][\w.\-]*|'[^']*'|\"[^\"]*\"):(?P<rest>.*)$")
_ITEM = re.compile(r"^(?P<indent> *)- (?P<item>.*)$")


# -- the configuration reference -------------------------------------------------------------------

def _split_comment(text: str) -> tuple[str, str]:
    """``value  # comment`` -> (value, comment); a ``#`` inside quotes or braces is not a comment."""
    depth, quote = 0, None
    for i, ch in enumerate(text):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "#" and depth == 0 and (i == 0 or text[i - 1] in " \t"):
            return text[:i].strip(), text[i + 1:].strip()
    return text.strip(), ""


def parse_yaml(path: Path) -> dict[str, Any]:
    """A conf file's header comment, its defaults list and its keys, in file order, with comments.

    Values come from PyYAML (the file is parsed as Hydra reads it); the line scan only finds each
    key's dotted path, the comment on its line and the comment lines just above it.
    """
    text = path.read_text()
    data = yaml.safe_load(text) or {}
    lines = text.splitlines()
    header, package, i = [], None, 0
    while i < len(lines) and lines[i].lstrip().startswith("#"):
        line = lines[i].strip().lstrip("#").strip()
        if line.startswith("@package"):
            package = line.split(None, 1)[1]
        else:
            header.append(line)
        i += 1
    keys: list[dict[str, Any]] = []
    defaults: list[tuple[str, str]] = []
    stack: list[tuple[int, str]] = []  # (indent, key) of the mappings the current line is inside
    above: list[str] = []
    in_defaults = False
    for line in lines[i:]:
        stripped = line.strip()
        if not stripped:
            above = []
            continue
        if stripped.startswith("#"):
            above.append(stripped.lstrip("#").strip())
            continue
        item = _ITEM.match(line)
        if item and in_defaults:
            value, comment = _split_comment(item["item"])
            defaults.append((value, comment))
            above = []
            continue
        m = _KEY.match(line)
        if not m:
            above = []
            continue
        indent, key = len(m["indent"]), m["key"].strip("'\"")
        while stack and stack[-1][0] >= indent:
            stack.pop()
        dotted = ".".join([k for _, k in stack] + [key])
        value_text, comment = _split_comment(m["rest"])
        in_defaults = dotted == "defaults"
        if not in_defaults:
            keys.append({"key": dotted, "value": _lookup(data, dotted), "leaf": value_text != "",
                         "comment": " ".join([*above, comment]).strip()})
        if value_text == "":
            stack.append((indent, key))
        above = []
    found = {k["key"] for k in keys}
    flow = tuple(k["key"] + "." for k in keys if k["leaf"])  # `key: {a: 1}` shows its whole mapping
    missing = sorted(p for p in _leaves(data) if p not in found and p != "defaults" and not p.startswith(flow))
    if missing:  # a construct the line scan does not read: fail the build rather than drop keys
        raise ValueError(f"docs/hooks.py: {path.relative_to(ROOT)}: keys not found by the line scan: {missing}")
    return {"header": " ".join(header).strip(), "package": package, "defaults": defaults, "keys": keys}


def _leaves(data: dict[str, Any], prefix: str = "") -> list[str]:
    """Every key path of a loaded file down to its leaves (an empty mapping is a leaf)."""
    out = []
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        out += _leaves(v, key) if isinstance(v, dict) and v else [key]
    return out


def _lookup(data: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(data, dict) or part not in data:
            return None
        data = data[part]
    return data


def _show(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict | list):
        return yaml.safe_dump(value, default_flow_style=True, width=10_000).strip()
    return str(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _code(text: str) -> str:
    text = _cell(text)
    return f"`` {text} ``" if "`" in text else f"`{text}`"


def _schema_types(rel: str, parsed: dict[str, Any]) -> tuple[dict[str, str], set[str] | None, bool]:
    """The type of each key of a conf file, from the schemas its defaults list names
    (hopper_rl/schema.py); the top-level blocks they cover (None: the whole file); and whether the
    file names a schema itself (then it must set every field of it, and no other key there)."""
    from hopper_rl import schema

    types: dict[str, str] = {}
    scope: set[str] | None = set()
    names_one = False
    for value, _ in parsed["defaults"]:
        m = re.fullmatch(rf"/?{schema.GROUP}(?:/(?P<sub>[\w/]+))?/(?P<name>\w+)@_here_", value)
        top = re.fullmatch(rf"{schema.GROUP}@(?P<pkg>\w+): (?P<name>\w+)", value)
        if m:
            group = schema.GROUP + (f"/{m['sub']}" if m["sub"] else "")
            types.update(_typed_keys(schema.SCHEMAS[(group, m["name"])], ""))
            scope, names_one = None, True
        elif top:
            types.update(_typed_keys(schema.SCHEMAS[(schema.GROUP, top["name"])], top["pkg"] + "."))
            if scope is not None:
                scope.add(top["pkg"])
            names_one = True
    if rel == "config.yaml":  # the top-level scalars, from its primary schema (its blocks: the entries above)
        types.update({k: v for k, v in _typed_keys(schema.RunConfig, "").items() if k in schema.TOP_SCALARS})
    if rel.startswith("agent/torchrl/"):  # its keys are the agent schema's `torchrl` block
        types.update(_typed_keys(schema.AgentTorchRL, ""))
        scope, names_one = None, True
    return types, scope, names_one


def _typed_keys(cls: type, prefix: str) -> dict[str, str]:
    """Every key of a schema with its type; a nested schema's key with the schema's name."""
    from dataclasses import fields

    from hopper_rl import schema

    out = dict(schema.schema_fields(cls, prefix))
    for f in fields(cls):
        inner = schema._schema_of(f.type)
        if inner is not None:
            out.setdefault(prefix + f.name, inner.__name__)
            out.update({k: v for k, v in _typed_keys(inner, f"{prefix}{f.name}.").items() if k not in out})
    return out


def _check_drift(rel: str, parsed: dict[str, Any], types: dict[str, str], scope: set[str] | None) -> None:
    """A file that names its schema sets exactly the schema's keys (the YAML holds every value)."""
    # blocks another defaults entry fills (agent/dqn.yaml's `torchrl: dqn`: agent.torchrl) are its file's
    elsewhere = [m[1] for v, _ in parsed["defaults"] if (m := re.fullmatch(r"(\w+): \w+", v))]

    def covered(key: str) -> bool:
        return (scope is None or key.split(".")[0] in scope) and key.split(".")[0] not in elsewhere

    flow = [k["key"] for k in parsed["keys"] if k["leaf"] and isinstance(k["value"], dict)]
    set_keys = {k["key"] for k in parsed["keys"]}
    untyped = sorted(k["key"] for k in parsed["keys"] if k["leaf"] and covered(k["key"]) and k["key"] not in types)
    unset = sorted(k for k in types if covered(k) and k not in set_keys
                   and not any(k.startswith(f + ".") for f in flow))
    if untyped or unset:
        raise ValueError(f"docs/hooks.py: conf/{rel} and its schema differ: keys without a type {untyped}, "
                         f"schema keys the file does not set {unset}")


def _section(title: str, rel: str, parsed: dict[str, Any], level: int) -> list[str]:
    out = [f"{'#' * level} {title}", "", f"`conf/{rel}`", ""]
    types, scope, names_one = _schema_types(rel, parsed)
    if names_one:
        _check_drift(rel, parsed, types, scope)
    if parsed["header"]:
        out += [_cell(parsed["header"]), ""]
    if parsed["package"]:
        out += [f"Package `{parsed['package']}`: its keys are set from the top of the config tree.", ""]
    if parsed["defaults"]:
        out += ["Defaults list: " + "; ".join(
            _code(v) + (f" ({_cell(c)})" if c else "") for v, c in parsed["defaults"]) + ".", ""]
    if parsed["keys"]:
        out += ["| key | type | default | what it is |", "|---|---|---|---|"]
        for k in parsed["keys"]:
            shown = _code(_show(k["value"])) if k["leaf"] else ""
            kind = _code(types[k["key"]]) if k["key"] in types else ""
            out.append(f"| `{k['key']}` | {kind} | {shown} | {_cell(k['comment'])} |")
        out.append("")
    return out


def config_reference() -> str:
    """The whole page, from every ``conf/**/*.yaml``."""
    out = [
        "# Configuration reference",
        "",
        "Generated from the YAML files under `conf/` and the typed schemas of `hopper_rl/schema.py`",
        "when the site is built (`docs/hooks.py`): every entry point's config, every config group with",
        "each of its options, every key with its type, its default and the comment beside it in the",
        "file. A file that names its schema must set exactly the schema's keys, or the build fails. Edit",
        "the YAML files and the schemas, not this page. How the groups fit together, and which keys",
        "never change what is learned: [Agents and training](agents.md).",
        "",
        "Every group composes onto its schema (a dataclass in Hydra's ConfigStore, group",
        "`hopper_schema/...`), so a key the schema lacks (`agent.lrr=0.1`) or a value of the wrong type",
        "(`env.num_envs=x`) is refused while the config is composed: one line, exit status 2, with the",
        "closest valid name (`did you mean agent.lr?`); so is a group option that does not exist",
        "(`terrain=b`: `did you mean terrain=B?`). A key a schema does not list is still added with",
        "`+` (`+agent.init=pretrained`). What types cannot say (ranges, choices, rules across keys)",
        "is checked next to each schema before a run starts. `--help` of every entry point lists the",
        "groups and the most used keys with their types and values.",
        "",
        "Renamed options (the old names are deprecated aliases for one release: they compose to the",
        "same config and print one warning line): `agent=fast` -> `agent=tabular`, `+preset=fast` ->",
        "`+preset=tabular`. `+exp=perturb1pct` .. `perturb4pct` are `+exp=perturb` (terrain B,",
        "perturbation seed 2020) at 1-4 % (`+exp=perturb terrain.perturb.percent=N`); note that",
        "`+exp=terrainB terrain.perturb.percent=4` keeps terrain B's seed 0, another map.",
        "",
        "Set a key with `key=value` (`agent.lr=0.001`), pick a group's option with `group=option`",
        "(`terrain=B`), add an experiment or preset with `+exp=NAME` / `+preset=NAME`, and a key a",
        "file does not list with `+key=value`. Hydra's `--cfg job` prints the composed config:",
        "`python -m hopper_rl.run +exp=perturb4pct --cfg job`.",
        "",
        "## Entry points",
        "",
    ]
    for name, command in ENTRY_POINTS.items():
        out += _section(f"{name}.yaml: `{command}`", f"{name}.yaml", parse_yaml(CONF / f"{name}.yaml"), 3)
    extra = sorted(p.stem for p in CONF.glob("*.yaml") if p.stem not in ENTRY_POINTS)
    for name in extra:  # a top-level file no entry point names yet still gets its section
        out += _section(f"{name}.yaml", f"{name}.yaml", parse_yaml(CONF / f"{name}.yaml"), 3)
    out += ["## Config groups", ""]
    groups = sorted({p.parent.relative_to(CONF).as_posix() for p in CONF.rglob("*.yaml") if p.parent != CONF})
    out += ["| group | chosen with | options |", "|---|---|---|"]
    for g in groups:
        options = sorted(p.stem for p in (CONF / g).glob("*.yaml"))
        how = GROUP_HOW.get(g, f"{g}=NAME")
        out.append(f"| [`{g}`](#group-{_slug(g)}) | `{how}` | " + ", ".join(f"`{o}`" for o in options) + " |")
    out.append("")
    for g in groups:
        out += [f"### Group `{g}` {{ #group-{_slug(g)} }}", ""]
        for p in sorted((CONF / g).glob("*.yaml")):
            out += _section(f"`{g}={p.stem}`", f"{g}/{p.name}", parse_yaml(p), 4)
    return "\n".join(out) + "\n"


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


# -- the repository's result pages -------------------------------------------------------------------

def _included_files() -> list[str]:
    found = []
    for entry in INCLUDED:
        p = ROOT / entry
        paths = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
        for q in paths:
            rel = q.relative_to(ROOT).as_posix()
            if q.suffix in SUFFIXES and "/." not in "/" + rel and "__pycache__" not in rel:
                found.append(rel)
    return found


def _listing(folder: str, names: list[str]) -> str:
    """A generated page for a served folder that has no README: its files, linked."""
    lines = [f"# `{folder}/`", "", "Files in this folder of the repository:", ""]
    lines += [f"- [`{n.removesuffix('index.md').removesuffix('README.md')}`]({n})" for n in names]
    return "\n".join(lines) + "\n"


def on_files(files: Files, config: Any) -> Files:
    files.append(File.generated(config, "config.md", content=config_reference()))
    folders: dict[str, list[str]] = {}
    for rel in _included_files():
        if files.get_file_from_path(rel) is None:
            files.append(File.generated(config, rel, abs_src_path=str(ROOT / rel)))
        parts = rel.split("/")
        for depth in range(1, len(parts)):  # every folder up the path lists the next entry down
            entry = parts[depth] + ("/" if depth < len(parts) - 1 else "")
            names = folders.setdefault("/".join(parts[:depth]), [])
            if entry not in names:
                names.append(entry)
    def page_of(folder: str) -> str:  # the page a folder's link opens: its README, else its listing
        return "README.md" if "README.md" in folders[folder] else "index.md"

    for folder, names in folders.items():
        if page_of(folder) == "index.md" and "index.md" not in names:
            linked = [n + page_of(f"{folder}/{n[:-1]}") if n.endswith("/") else n for n in names]
            files.append(File.generated(config, f"{folder}/index.md", content=_listing(folder, linked)))
    return files


_LINK = re.compile(r"(\]\()([^)\s#]+)([^)]*\))")


def on_page_markdown(markdown: str, page: Any, config: Any, files: Files) -> str:
    """Links to folders point at the folder's README (or its generated listing); in an included
    repository page, a link to a repository file that is not served (the README) is pointed at
    the page that now holds its content, and a link into ``docs/`` at that page of the site."""
    src = page.file.src_uri
    here = posixpath.dirname(src)
    included = any(src == e or src.startswith(e + "/") for e in INCLUDED)

    def fix(m: re.Match[str]) -> str:
        target = m.group(2)
        if "://" in target or target.startswith(("/", "mailto:")):
            return m.group(0)
        path = posixpath.normpath(posixpath.join(here, target))
        new = None
        if target.endswith("/"):
            for name in ("README.md", "index.md"):
                if files.get_file_from_path(f"{path}/{name}") is not None:
                    new = f"{path}/{name}"
                    break
        elif included and path in REDIRECTS:
            new = REDIRECTS[path]
        elif included and path.startswith("docs/"):  # a page of docs/, seen from the repository
            new = path.removeprefix("docs/")
        if new is None:
            return m.group(0)
        return m.group(1) + posixpath.relpath(new, here or ".") + m.group(3)

    return _LINK.sub(fix, markdown)
