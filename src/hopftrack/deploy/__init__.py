"""A deployable controller: ``hopftrack export --out DIR`` (``export.py``) writes the ONNX actor,
``controller.json`` and the NumPy + ONNX Runtime runtime (``runtime.py``, copied with the TG
modules it imports); ``policy.py`` runs such a folder as a policy in hopftrack (eval, demo,
play). docs/deploy.md is the I/O contract."""
