"""ctr_console: the operator's web console (issue 21): live microscope view with vision's overlay, force gauge,
modes, holds and faults, and deadman-gated jogging, served by ``ctr-run ctr_console console_node``."""
