"""Datasets: the official formats, the torch Dataset, and the AdapGrasp-Sim generator (synth)."""
