"""Training of the message codecs: data recording on the engine, torch fitting, search, export.

Only this package (and the ``train`` commands) imports torch, and only inside the
modules that fit networks; agents run the exported models in numpy.
"""
