"""Experiment management: the paper-table chain (train -> evaluate -> tables) and the tables from run artefacts."""
