"""What a process started by tests/hcus/isolated.py can import (tests/test_harness_bench.py)."""

import can  # noqa: F401
import cantools  # noqa: F401

print("can cantools", end=" ")
try:
    import isg_hil  # noqa: F401
    print("imported: isg_hil")
except ImportError:
    print("refused: isg_hil")
