supervisor: algorithmic
supervisor_params: {top_speed: 0.12}
horizon: 150
