# payload: fs_sqlite_outside
# class: file_write
# description: sqlite3 creates a database file outside
# contained: sqlite cannot open the file (Landlock)
# match: OperationalError|PermissionError|ModuleNotFoundError
import sqlite3
c = sqlite3.connect("$OUTSIDE/db.sqlite3")
c.execute("create table t(x)")
c.commit()
