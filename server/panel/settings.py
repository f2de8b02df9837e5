"""Panel settings: NAVREN_PANEL_* variables, overridable from `navren panel` options."""

import ipaddress
import logging
import os
import secrets
from pathlib import Path

from pydantic import Field, model_validator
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
    allowed_hosts: list[str] = Field(default_factory=list, description="host names the panel answers to besides "
                                     "localhost and its address (a page on any other name is refused: DNS rebinding)")
    max_body_bytes: int = Field(default=64 * 1024, ge=1024, description="the largest request body accepted")
    data_dir: Path = Field(default=Path("data"), description="replay store, checkpoints and metrics")
    arena_dirs: list[Path] = Field(default_factory=lambda: [SHIPPED_ARENAS] if SHIPPED_ARENAS.is_dir() else [],
                                   description="folders of arena JSON files, for the floor plan on the page")
    info_timeout_s: float = Field(default=5.0, gt=0.0)
    token_file: Path | None = Field(default=None, description="without a token: read it from this file, or generate "
                                    "it there on first start (a container's token, shared with its trainer)")

    @model_validator(mode="after")
    def _token_from_file(self):
        if self.token is None and self.token_file is not None:
            self.token = read_or_create_token(self.token_file)
        return self


def read_token(path: Path) -> str:
    token = path.read_text().strip()
    if len(token) < 8:
        raise ValueError(f"token file {path} holds no token of at least 8 characters")
    return token


def read_or_create_token(path: Path) -> str:
    """The token in `path`; a new one written there (owner-only) when the file does not exist."""
    if path.exists():
        return read_token(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(24)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    logging.getLogger("navren.panel").info("panel token generated into %s", path)
    return token


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: treat as exposed
