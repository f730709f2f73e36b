"""Decisions on top of a detector: AdapGrasp's Algorithm 1 and the safety-optimized strategy."""
