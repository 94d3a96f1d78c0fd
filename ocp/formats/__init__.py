"""The data formats of laps: closed tracks (:mod:`.track`), the shipped circuits and the loading of a
track by name (:mod:`.circuits`, :mod:`.default_circuit`), racing lines (:mod:`.racing_line`).
No solver: the browser demo reads tracks and lines through these modules."""
