"""The service's HTTP layer: the routes (:mod:`.routes`), the pydantic models built from the typed
requests (:mod:`.models`) and their JSON Schemas (:mod:`.schemas`), the error answers
(:mod:`.errors`) and the outer ASGI layer (:mod:`.guard`). :func:`app.service.create_app` assembles
them; nothing here imports it."""
