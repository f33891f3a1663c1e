"""``python -m edagait_jax.cli``: the command line as the console script runs it (a Ctrl-C
while the package imports JAX and MuJoCo is one line and status 130 here too: the package's
``__init__`` guards its imports when the process was started this way)."""

from edagait_jax.cli import exit_process, main

if __name__ == "__main__":
    exit_process(main())
