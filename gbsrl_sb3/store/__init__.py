"""What a run leaves on disk and how it is compared: the run-dir format (:mod:`.rundir`), the
differences between two saved configurations (:mod:`.diff`) and a run's provenance
(:mod:`.provenance`). This layer imports neither SB3 nor torch at import time; training,
evaluation, sweeps, tuning, export and the reports all read and write run dirs through it."""
