"""pytest set-up for bihap_feedback: import the package from source; helpers in fb_script.py."""

from __future__ import annotations

import importlib
import os
import sys

_TEST_DIR = os.path.dirname(os.path.abspath(__file__))
_PKG_ROOT = os.path.dirname(_TEST_DIR)
for _p in (_PKG_ROOT, _TEST_DIR):  # the package from source; fb_script.py
    if _p not in sys.path:
        sys.path.insert(0, _p)

# pytest's --import-mode=importlib names this file "bihap_feedback.test.conftest" and
# registers the *outer* folder bihap_feedback/ as a namespace package "bihap_feedback",
# which hides the real package. Put the real one back before anything imports it.
_shadow = sys.modules.get("bihap_feedback")
if _shadow is not None and getattr(_shadow, "__file__", None) is None:
    del sys.modules["bihap_feedback"]
    _real = importlib.import_module("bihap_feedback")
    for _name, _mod in list(sys.modules.items()):
        if _name.startswith("bihap_feedback.") and not hasattr(_real, _name.split(".")[1]):
            setattr(_real, _name.split(".")[1], _mod)  # keep bihap_feedback.test reachable
