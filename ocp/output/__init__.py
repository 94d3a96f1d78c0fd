"""A solved lap's files (:mod:`.lap_files`), plots (:mod:`.plots`) and time-based telemetry
(:mod:`.telemetry`)."""
