"""ctr_common: node plumbing shared by every ctr-stent node (QoS, validation, diagnostics, process launcher)."""
