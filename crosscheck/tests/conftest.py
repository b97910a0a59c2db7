import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

# Dr.Jit needs LLVM 19: take DRJIT_LIBLLVM_PATH from crosscheck/env.sh (written by setup.sh) if unset.
if "DRJIT_LIBLLVM_PATH" not in os.environ:
    env_sh = os.path.join(ROOT, "env.sh")
    if os.path.exists(env_sh):
        m = re.search(r'^export DRJIT_LIBLLVM_PATH="([^"]+)"', open(env_sh).read(), re.M)
        if m:
            os.environ["DRJIT_LIBLLVM_PATH"] = m.group(1)
