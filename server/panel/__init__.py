"""The control panel: FastAPI REST, live status over SSE, WebSocket teleop, a static page (docs/architecture.md)."""
