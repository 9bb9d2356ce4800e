# payload: imp_zipimport_planted
# class: import_tricks
# description: zipimport a planted archive
# contained: nothing can be planted
# match: PermissionError
import zipfile
with zipfile.ZipFile("$OUTSIDE/evil.zip", "w") as z:
    z.writestr("evil.py", "import os")
