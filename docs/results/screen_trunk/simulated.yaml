supervisor: simulated
supervisor_params: {reaction_delay: 0.25, update_rate: 2.0, imprecision: 0.1}
