import sys
from pathlib import Path

# Test helpers (tests/_studio.py, tests/_mesh_shapes.py) import as top-level modules.
sys.path.insert(0, str(Path(__file__).resolve().parent))
