"""Input and output support shared by every layer: validation of user values, JSON-safe
conversion, the names a command accepts, run directories written atomically, terminal formatting.

    validation   checks of numbers, shapes and finiteness with one-line errors
    jsonsafe     numpy values and non-finite floats to JSON
    choices      the names of controllers, backends, trajectories and disturbances a command accepts
    outputs      run directories, atomic writes, case stores, signal handling while writing
    formatting   the terminal summary of a run's metrics
    progress     progress bars on a terminal (bench's cases, run's and paper's simulated time)

Nothing here knows robots or controllers.
"""
