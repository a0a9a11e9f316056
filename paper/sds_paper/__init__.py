"""The paper's benchmark, built on :mod:`torchrl_sds`: the labellings SDS is compared with, run
records keyed by the code that learned them, the settings of the driver's command line, and the
networks, losses and plots of its runs.

It depends on ``torchrl_sds``; ``torchrl_sds`` never imports it.
"""
