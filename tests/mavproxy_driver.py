"""MAVProxy in its own process, fed commands on stdin, its output collected: for the MAVProxy tests."""
from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest


class MavProxy:
    """`mavproxy.py --master=udpin:127.0.0.1:PORT --mav20` (skips the test when MAVProxy is not installed)."""

    def __init__(self, port: int, cwd: Path):
        exe = Path(sys.executable).with_name("mavproxy.py")
        if not exe.exists():
            pytest.skip("MAVProxy is not installed next to this Python (pip install MAVProxy)")
        self.p = subprocess.Popen([str(exe), f"--master=udpin:127.0.0.1:{port}", "--mav20"], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd)
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(iter(self.p.stdout.readline, "")), daemon=True).start()

    def expect(self, text: str, timeout: float = 10.0, exact: bool = False) -> bool:
        """True once a line has `text` in it (or, exact, is `text`), False after `timeout` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any((ln.strip() == text) if exact else (text in ln) for ln in self.lines):
                return True
            time.sleep(0.05)
        return False

    def send(self, command: str) -> None:
        self.p.stdin.write(command + "\n")
        self.p.stdin.flush()

    def tail(self) -> str:
        return "".join(self.lines)[-3000:]

    def close(self) -> None:
        self.p.terminate()
        try:
            self.p.wait(timeout=5)
        except subprocess.TimeoutExpired:   # MAVProxy can linger unloading its modules
            self.p.kill()
            self.p.wait(timeout=5)
