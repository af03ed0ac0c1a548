"""What a run writes and shows: writers on frame triggers and their registry (:mod:`.writers`),
one module per format (:mod:`.dcd`, :mod:`.h5md`, :mod:`.gsd`), the checkpoint
(:mod:`.checkpoint`), files read whole (:mod:`.output`), an OpenMM reporter (:mod:`.reporter`),
progress (:mod:`.progress`) and plots (:mod:`.plots`)."""
