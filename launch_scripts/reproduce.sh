#!/usr/bin/env bash
# Reproduce the paper's section IV end to end (`qvec reproduce`, nodes/tools/src/reproduce/):
# every cell (cost case x operator) and seed trained over DDS on the MuJoCo scene, evaluated
# greedily (5 recorded episodes), classified against the cell's expected behaviour; writes
# docs/results.md with plots and docs/results/runs/*.json. Resumes where it stopped.
# `launch_scripts/reproduce.sh --help` lists the options (cells, seeds, episodes, jobs, ...).
exec "$(dirname "${BASH_SOURCE[0]}")/qvec.sh" reproduce "$@"
