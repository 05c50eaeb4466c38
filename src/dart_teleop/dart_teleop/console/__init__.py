"""The operator console: a web page served by the `console` node, and the `console` source.

  node.py     `ros2 run dart_teleop console`: watches the graph, serves the page (web.py), turns
              the browser's keys and gamepad into a command on dart/console/cmd and its episode
              buttons into dart/operator/key
  web.py      the aiohttp app in its own thread: the page, its named static files, one
              WebSocket per browser (state and JPEG frames out, operator input in)
  source.py   `ConsoleSource`: the teleop source that labels from dart/console/cmd (no aiohttp:
              the teleop process loads it)
  static/     index.html, console.js, console.css

Nothing is imported here, so loading the source does not load the web stack.
"""
