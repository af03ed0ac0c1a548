import sys
from pathlib import Path

# Test modules share small fixtures by import (e.g. test_platforms uses test_engines' particles).
sys.path.insert(0, str(Path(__file__).resolve().parent))
