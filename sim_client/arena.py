"""Arena files (docs/architecture.md, Arenas): JSON validated by pydantic, so new arenas need no code."""

import json
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

ARENA_DIR = Path(__file__).parent / "arenas"

RGB = Annotated[list[Annotated[float, Field(ge=0.0, le=1.0)]], Field(min_length=3, max_length=3)]
XY = Annotated[list[float], Field(min_length=2, max_length=2)]
XYZ = Annotated[list[float], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Texture(_Strict):
    """A world-scale surface texture: the body's colour blended into color2 by the pattern."""
    pattern: Literal["plaster", "tiles", "planks", "checker", "stripes", "fabric"]
    tile_m: float = Field(gt=0.02, le=20.0)  # the size of one texture tile in metres
    color2: RGB | None = None  # default: the body's colour, darker
    seed: int = Field(default=0, ge=0)


class Wall(_Strict):
    from_: XY = Field(alias="from")
    to: XY
    height: float = Field(gt=0.0, le=20.0)
    thickness: float = Field(default=0.12, gt=0.0, le=2.0)
    glass: bool = False  # collides; the pane is see-through, its frame is drawn (sim_client/glass.py)
    glass_frames: bool = True  # False: a fully invisible pane (a hard case)
    color: RGB | None = None
    texture: Texture | None = None


class BoxObject(_Strict):
    kind: Literal["box"]
    label: str = ""
    center: XYZ
    size: Annotated[list[Annotated[float, Field(gt=0.0)]], Field(min_length=3, max_length=3)]
    yaw_deg: float = 0.0
    color: RGB | None = None
    texture: Texture | None = None


class CylinderObject(_Strict):
    kind: Literal["cylinder"]
    label: str = ""
    center: XYZ
    radius: float = Field(gt=0.0)
    height: float = Field(gt=0.0)
    color: RGB | None = None
    texture: Texture | None = None


class Start(_Strict):
    xy: XY
    yaw_deg: float = 0.0


class Arena(_Strict):
    name: str = Field(min_length=1)
    units: Literal["m"] = "m"
    flight_height: float = Field(gt=0.0, le=10.0)
    walls: list[Wall] = Field(default_factory=list)
    objects: list[Annotated[BoxObject | CylinderObject, Field(discriminator="kind")]] = Field(default_factory=list)
    starts: list[Start] = Field(min_length=1)
    floor_color: RGB | None = None
    floor_texture: Texture | None = None
    ceiling_color: RGB | None = None


class ArenaError(ValueError):
    pass


def arena_names() -> list[str]:
    return sorted(p.stem for p in ARENA_DIR.glob("*.json"))


def resolve_arena(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".json" or p.exists():
        return p
    shipped = ARENA_DIR / f"{name_or_path}.json"
    if not shipped.exists():
        raise ArenaError(f"unknown arena {str(name_or_path)!r}: not a file, and not one of {arena_names()}")
    return shipped


def load_arena(name_or_path: str | Path) -> Arena:
    """Loads a shipped arena by name or any arena file by path; errors name file and field."""
    path = resolve_arena(name_or_path)
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ArenaError(f"{path}: no such arena file") from None
    except OSError as e:  # a directory, no permission, ...
        raise ArenaError(f"{path}: cannot read arena file ({e.strerror or e})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ArenaError(f"{path}: not valid JSON ({e})") from None
    except RecursionError:
        raise ArenaError(f"{path}: JSON nested too deep to be an arena") from None
    try:
        return Arena.model_validate(raw)
    except ValidationError as e:
        first = e.errors()[0]
        loc = ".".join(str(x) for x in first["loc"]) or "(root)"
        more = f" (and {e.error_count() - 1} more problems)" if e.error_count() > 1 else ""
        raise ArenaError(f"{path}: field '{loc}': {first['msg']}{more}") from None
