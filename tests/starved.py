"""Readers in processes of their own that a test starves of CPU (SIGSTOP) while the graph
goes on: the scripts' shared end."""

import signal
import subprocess

__all__ = ["end_reader"]


def end_reader(reader: subprocess.Popen) -> None:
    """Continue a starved reader (it may be stopped) and end it."""
    reader.send_signal(signal.SIGCONT)
    reader.terminate()
    try:
        reader.wait(timeout=30)
    except subprocess.TimeoutExpired:
        reader.kill()
