"""The flight runtime: links to vehicles, the one loop, sessions, flights, processes."""
