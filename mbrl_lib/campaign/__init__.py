"""Above single runs: the reproduction queue of both assignments (``mbrl reproduce``), sweeps on
one machine or as Ray tasks (``mbrl sweep``), and the report of what the committed runs reached
(``mbrl report``): the assignments' expectations, the runs read and summarized, where each run
comes from and whether today's code still behaves as the code that made it, and the markdown."""
