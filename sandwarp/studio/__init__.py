"""``sandwarp studio``: a local web page over the live sand simulation.

``session`` steps the same MPM solver and edit schedule ``sandwarp simulate`` uses in a
background thread and records every user action as a ``sandwarp.edits/1`` action;
``protocol`` validates the page's messages; ``server`` serves the page and the WebSocket
(aiohttp, a core dependency).
"""
