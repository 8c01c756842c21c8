"""The browser status dashboard (FastAPI)."""
