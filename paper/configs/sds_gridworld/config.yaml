# paper/sds_gridworld.py's configuration: the settings are its Config (typed and checked; `--help`
# lists each with its meaning).
defaults:
  - sds_gridworld  # Config, registered by the script
  - override hydra/job_logging: stdout  # the script prints; no log file beside the run
  - override hydra/help: sds_gridworld
  - _self_

hydra:
  run:
    dir: ${output_dir}  # hydra's copy of the settings (.hydra/) lives in the run's folder
  sweep:
    dir: ${output_dir}
    subdir: ${hydra.job.override_dirname}  # each job's folder is named by its overrides
  job:
    chdir: false  # a relative output_dir is the caller's
    config:
      override_dirname:
        # what does not change what a job learns does not name its folder
        exclude_keys: [output_dir]
  callbacks:
    check_settings:  # a wrong value is refused before hydra makes the run's folder
      _target_: sds_paper.cli.CheckSettings
