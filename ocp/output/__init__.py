"""A solved lap's files (:mod:`.lap_files`), plots (:mod:`.plots`) and time-based telemetry
(:mod:`.telemetry`); a g-g-V envelope's files (:mod:`.ggv_files`)."""
