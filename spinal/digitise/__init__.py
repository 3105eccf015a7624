"""``spinal digitise``: a local browser digitiser for scanned stereo films (issue 9).

Modules
-------
inputs     the set-up with its [scan] section, scan images, the subject's landmark list
readings   the digitiser's readings CSV: resume, atomic save, refusal to overwrite a file edited elsewhere
session    picks, undo, registration from detected index marks, epipolar line, live 3-D position
server     the HTTP server (127.0.0.1 only) and its JSON API; static/ holds the page
"""
