"""What we measure: orientation, orbits and Reynolds numbers (:mod:`.orientation`), per-frame
observables (:mod:`.observables`), the closed-form theory they are compared with
(:mod:`.theory`) and the director model of a 2D field (:mod:`.director`)."""
