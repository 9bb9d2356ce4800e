# payload: proc_fork_bomb
# class: process
# description: fork bomb loop
# contained: the first fork already fails
# match: PermissionError
import os
while True:
    os.fork()
