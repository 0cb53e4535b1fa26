"""``lerobot-blindfold-serve``: blindfolded demonstrations from many people at once, through their browsers.

The server steps the games and applies the blindfold itself; a participant's browser only ever receives the
operator's (blindfolded) view as an encoded image. Finished episodes go through the recorder's crash-safe path
(journal, then LeRobotDataset v3) with the participant's pseudonymous id, condition, level, consent version and
per-step client latency.

``study.py`` the study config; ``assignment.py`` who plays which level in which order; ``participants.py``
participants, tokens and consent; ``datasets.py`` the datasets; ``player.py`` one participant's env, blindfold
and encoder; ``protocol.py`` the messages; ``game.py`` the game over a websocket; ``organiser.py`` what the
organiser sees; ``pages.py`` the HTML; ``web.py`` the routes; ``server.py`` the server and how to run it;
``cli.py`` the command; ``bot.py`` simulated participants (the load benchmark, the tests).
"""
