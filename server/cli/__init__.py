"""Every `navren` verb, one module each; `main.py` is the entry point."""
