"""Identification of a robot's dynamics from a torque log: `adaptive-tracking identify`.

    log = read_log("panda_log.csv", loaded.coordinates.joint_names)      # logs
    filtered = preprocess(log)                                           # resample, filter, q''
    check_excitation(filtered)
    result = identify_base_parameters(loaded, filtered, validation=0.3)  # least_squares
    fit = feasible_fit(result)                                           # feasible (cvxpy)
    theta_d0 = initial_dynamic_estimates("identification.json", control_model)  # initial

The modules, each importing only those before it:
    logs           reading CSV / NPZ logs, refusals, resampling, Savitzky-Golay filtering
    least_squares  the project's base regressor with joint terms, fitted by least squares
    window_choice  the filter window chosen by cross-validation on the training part
    feasible       physically consistent link parameters (LMI / SDP fit, optional cvxpy)
    report         identification.json, identified.urdf, the torque plot
    initial        identification.json -> initial estimates theta_d_hat(0) of a control model
    synthetic      synthetic logs of a known truth, written as a real robot writes them
"""
