"""The --json contract in a real process: stdout is exactly one JSON object."""

from __future__ import annotations

import json
import subprocess
import sys


def test_json_stdout_is_one_object_even_if_native_code_prints():
    code = (
        "import os, sys; sys.argv = ['dartmpc', 'tracks', '--json'];"
        "import dartmpc.cli as c; c._protect_json_stdout(); os.write(1, b'native noise\\n'); print('python noise');"
        "sys.argv = ['dartmpc', 'tracks', '--json']; c.main()"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         check=False)
    assert res.returncode == 0, res.stderr
    assert "native noise" in res.stderr and "python noise" in res.stderr
    obj = json.loads(res.stdout)
    assert [t["name"] for t in obj["tracks"]] == ["dart-gp", "dart-short", "dart-road"]
