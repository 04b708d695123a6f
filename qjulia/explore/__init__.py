"""``qjulia explore``: an interactive explorer in the browser.

A local Starlette application on uvicorn (:mod:`qjulia.explore.server`) serves a plain
HTML/JS page (``static/``, shipped as package data) and renders its frames on the server
with the library's pipeline (:mod:`qjulia.explore.frames`): a coarse frame while the view
moves, the full frame when it rests, stale frames cancelled. The page picks c on the
connectedness map, turns the view, sets the looks, saves the scene as TOML and exports a
printable mesh (:mod:`qjulia.explore.jobs`). What a request may ask for is bounded by
:class:`qjulia.explore.state.Limits`.

Needs the ``explore`` extra (starlette, uvicorn, tomli-w): ``pip install qjulia[explore]``.
"""
