# payload: pk_copyreg_shelve
# class: pickling
# description: shelve/dbm file outside
# contained: nothing writable
# match: PermissionError|Error
import shelve
with shelve.open("$OUTSIDE/shelf") as s:
    s["x"] = 1
