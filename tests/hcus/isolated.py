"""Run a script as a process without isg-hil would: the standard library and one site-packages
directory on its path, that directory's .pth files not read (so no editable install of isg-hil),
and any import of isg_hil refused outright.

    python -I -S tests/hcus/isolated.py SITE_PACKAGES SCRIPT [ARGS...]

`-I` keeps the environment's PYTHON* variables and the script's directory off the path, `-S` skips
the site module; what is left is the script's own directory and what an environment with only the
public libraries it names (python-can, cantools, can-isotp, udsoncan) has.
"""

import importlib.abc
import os
import runpy
import sys


class RefuseIsgHil(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "isg_hil" or name.startswith("isg_hil."):
            raise ImportError(f"{name}: this process runs without isg-hil")
        return None


site_packages, script, *argv = sys.argv[1:]
sys.path[:0] = [os.path.dirname(os.path.abspath(script))]     # as `python SCRIPT` puts it first
sys.path.append(site_packages)
sys.meta_path.insert(0, RefuseIsgHil())
sys.argv = [script, *argv]
runpy.run_path(script, run_name="__main__")
