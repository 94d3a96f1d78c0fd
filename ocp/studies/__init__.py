"""Studies built on laps: lap-time sensitivities (:mod:`.sensitivities`), comparisons of racing lines
(:mod:`.compare`), setup sweeps on Dask (:mod:`.sweep`)."""
