import sys
from pathlib import Path

# Test helpers (reference implementations, fixtures) import as plain modules.
sys.path.insert(0, str(Path(__file__).parent))
