"""The minimum-lap-time problem (:mod:`.problem`), its Radau transcription (:mod:`.transcription`,
:mod:`.assembly`, :mod:`.compiled`), the IPOPT solve (:mod:`.lap`), solved lines kept in the user
cache (:mod:`.line_cache`) and the checks of a solution (:mod:`.checks`)."""
