"""adapgrasp-lite: AdapGrasp and the safety-optimized grasping strategy, reproduced on a CPU."""
from adapgrasp_lite.util import cpu_dispatch as _cpu_dispatch

# Before anything imports numpy: one numpy / OpenBLAS code path on every x86-64 CPU (see the module).
_cpu_dispatch.hold()

__version__ = "0.1.0"
