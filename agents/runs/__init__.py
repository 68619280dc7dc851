"""The files a population run and a grid of runs consist of, and their one owner each.

* :mod:`.run_dir` - the run directory: every file name in it (:class:`~.run_dir.RunDirectory`);
* :mod:`.checkpoints`, :mod:`.metrics_log` - the member in training, ``metrics.csv``;
* :mod:`.locks` - one writer per directory (``flock``);
* :mod:`.member_record` - what a frozen member's metadata records of its training;
* :mod:`.grid_layout` - where a grid keeps its runs (written by ``ipd-reproduce``);
* :mod:`.grid_results` - a grid of finished run directories, ``RUN_DIR/<task>/<method>/``, read back.
"""
