# paper/sds_maze.py's configuration: the settings are its Config (typed and checked; `--help`
# lists each with its meaning), a preset, and for a benchmark a sweep (docs/sweeps.md).
defaults:
  - sds_maze  # Config, registered by the script
  - preset: quick
  - ablation: null
  - sweep: null
  - override hydra/launcher: joblib  # a multirun (-m) runs one job per core
  - override hydra/job_logging: stdout  # the script prints; no log file beside the run
  - override hydra/help: sds_maze
  - _self_

hydra:
  run:
    dir: ${output_dir}  # hydra's copy of the settings (.hydra/) lives in the run's folder
  sweep:
    dir: ${output_dir}
    subdir: ${hydra.job.override_dirname}  # each job's folder is named by its overrides
  job:
    chdir: false  # relative paths (data_root, output_dir, record) are the caller's
    config:
      override_dirname:
        # what does not change what a job learns (or names the sweep) does not name its folder
        exclude_keys: [sweep, output_dir, record, data_root, device, compile, threads, logger]
  callbacks:
    check_settings:  # a wrong value is refused before hydra makes the run's folder
      _target_: sds_paper.cli.CheckSettings
