supervisor: simulated
supervisor_params: {top_speed: 0.12, reaction_delay: 0.25, update_rate: 2.0, imprecision: 0.1}
horizon: 200
