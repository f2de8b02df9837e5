"""Panel settings: NAVREN_PANEL_* variables, overridable from `navren panel` options."""

import ipaddress
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

# The arenas shipped in this checkout, found as data files (the server never imports client code).
SHIPPED_ARENAS = Path(__file__).resolve().parents[2] / "sim_client" / "arenas"


class PanelSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="NAVREN_PANEL_", extra="ignore")
    host: str = Field(default="127.0.0.1", description="bind address; anything but loopback requires the token")
    port: int = Field(default=8000, ge=0, le=65535)
    token: str | None = Field(default=None, min_length=8,
                              description="bearer token for mutating calls; generated when exposed and unset")
    cors_origins: list[str] = Field(default_factory=list, description="origins allowed cross-origin (none: closed)")
    data_dir: Path = Field(default=Path("data"), description="replay store, checkpoints and metrics")
    arena_dirs: list[Path] = Field(default_factory=lambda: [SHIPPED_ARENAS] if SHIPPED_ARENAS.is_dir() else [],
                                   description="folders of arena JSON files, for the floor plan on the page")
    info_timeout_s: float = Field(default=5.0, gt=0.0)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: treat as exposed
