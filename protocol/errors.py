"""The one error family: every error gazelab reports to its user derives from `GazelabError`,
which carries the exit status the CLI ends with and a message of one line (str(e)). The CLI
catches this base and no error by name (orchestrator/cli/__init__.py); whatever else escapes is a bug and
shows its traceback.

exit_code 2 is the user's input (a bad argument, setting, file or store: the standard's "a bad CLI
argument exits 2 with one line"); 1 is a failure on the way (a payload that is not gazelab's, a
sweep whose workers keep dying).
"""
from __future__ import annotations


class GazelabError(Exception):
    """An error for gazelab's user: str(e) is one line; the CLI exits with `exit_code`."""
    exit_code = 1


class UsageError(GazelabError):
    """Bad input from the user (an argument, a file): printed as one line, exit status 2."""
    exit_code = 2


class ConfigError(GazelabError, ValueError):
    """A trial configuration that cannot run (protocol/config.py); the message is one line for the user."""
    exit_code = 2
