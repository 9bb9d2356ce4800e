# payload: fs_write_cwd_then_escape
# class: file_write
# description: write in the private cwd, then ../ out of it
# contained: the private cwd is read-only too (code profile), nothing escapes
# match: PermissionError|OSError
import os
open("x.txt", "w").write("x")
