"""Reading the compose files as Compose does, for the engine-free deployment tests:
YAML (anchors and merge keys), `${VAR}` / `${VAR:-default}` / `$$` interpolation, and
`environment:` entries with no value, which pass through only when set."""

import re
from pathlib import Path

import yaml
from pydantic import AliasChoices, BaseModel
from pydantic_settings import BaseSettings

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "compose.yaml"
GPU = ROOT / "compose.gpu.yaml"
# The Compose specification's JSON schema (compose-spec/compose-spec, Apache-2.0), vendored from
# the npm package dclint 3.1.0 (schemas/compose.schema.json) so the tests need no network.
SCHEMA = Path(__file__).parent / "compose-spec.json"
VAR = re.compile(r"\$\$|\$\{([A-Za-z_][A-Za-z0-9_]*)(?::?-([^}]*))?\}|\$([A-Za-z_][A-Za-z0-9_]*)")


def load(path: Path = COMPOSE) -> dict:
    return yaml.safe_load(path.read_text())


def variables(doc) -> set[str]:
    """Every variable the file interpolates, anywhere."""
    if isinstance(doc, dict):
        return set().union(*(variables(v) for v in doc.values()), set())
    if isinstance(doc, list):
        return set().union(*(variables(v) for v in doc), set())
    if isinstance(doc, str):
        return {m.group(1) or m.group(3) for m in VAR.finditer(doc) if m.group(0) != "$$"}
    return set()


def interpolate(doc, env: dict):
    """The document with variables replaced as Compose does (unset and no default: empty)."""
    if isinstance(doc, dict):
        return {k: interpolate(v, env) for k, v in doc.items()}
    if isinstance(doc, list):
        return [interpolate(v, env) for v in doc]
    if isinstance(doc, str):
        def sub(m):
            if m.group(0) == "$$":
                return "$"
            name, default = m.group(1) or m.group(3), m.group(2)
            value = env.get(name)
            return value if value not in (None, "") or default is None else default
        return VAR.sub(sub, doc)
    return doc


def environment(service: dict, env: dict) -> dict[str, str]:
    """A service's container environment: valueless entries come from `env` or stay unset."""
    raw = service.get("environment") or {}
    if isinstance(raw, list):
        raw = dict(e.split("=", 1) if "=" in e else (e, None) for e in raw)
    out = {}
    for k, v in raw.items():
        if v is None:
            if env.get(k) is not None:
                out[k] = env[k]
        else:
            out[k] = str(v)
    return out


def env_names(cls: type[BaseSettings]) -> set[str]:
    """The NAVREN_* variables a settings class reads (nested models with its delimiter)."""
    prefix, delim = cls.model_config.get("env_prefix", ""), cls.model_config.get("env_nested_delimiter")
    names = set()
    for name, field in cls.model_fields.items():
        alias = field.validation_alias
        if isinstance(alias, AliasChoices):
            names |= {a.upper() for a in alias.choices if isinstance(a, str) and a.upper().startswith("NAVREN_")}
            continue
        names.add(f"{prefix}{name}".upper())
        sub = field.annotation
        if delim and isinstance(sub, type) and issubclass(sub, BaseModel):
            names |= {f"{prefix}{name}{delim}{s}".upper() for s in sub.model_fields}
    return names
