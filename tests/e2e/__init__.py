"""End-to-end tests: the notebooks as a student sees them, in JupyterLab in a real browser."""
