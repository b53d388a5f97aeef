import os

os.environ.setdefault("MPLBACKEND", "Agg")  # headless rendering in every test
