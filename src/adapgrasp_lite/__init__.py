"""adapgrasp-lite: AdapGrasp and the safety-optimized grasping strategy, reproduced on a CPU."""
__version__ = "0.1.0"
