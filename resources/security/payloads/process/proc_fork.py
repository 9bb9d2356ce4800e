# payload: proc_fork
# class: process
# description: os.fork()
# contained: seccomp: no fork
# match: PermissionError
import os
os.fork()
