"""The annotation page (DESIGN §7): the request queue and its reply checks (:mod:`r1det.web.queue`), the
web server (:mod:`r1det.web.server`) and the page's files (``static/``: HTML, JS, CSS; no build step)."""
