supervisor: algorithmic
supervisor_params: {top_speed: 0.14}
horizon: 150
