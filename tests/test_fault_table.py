"""The fault script (``tests/fault_table.py``) against a real ``orthodem serve``, at its quick
counts: every row of the reliability table holds."""

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).with_name("fault_table.py")


def test_every_fault_of_the_table_holds():
    run = subprocess.run([sys.executable, str(SCRIPT), "--quick"], capture_output=True, text=True, timeout=900)
    print(run.stdout)
    assert run.returncode == 0, run.stdout + run.stderr[-2000:]
    assert "10 held, 0 broke" in run.stdout
