"""``python -m pedmujoco.observations``: print the observation tables of every variant.

A command path the docs use; the tables live in :mod:`pedmujoco.task.observations`."""

if __name__ == "__main__":
    from pedmujoco.task.observations import format_tables

    print(format_tables())
