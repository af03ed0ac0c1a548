"""What a run writes and shows: files (:mod:`.output`), progress (:mod:`.progress`) and plots
(:mod:`.plots`)."""
