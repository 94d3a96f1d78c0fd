"""Studies on the solved model: g-g-V envelopes (and, as they move here, sensitivities, comparisons, sweeps)."""
