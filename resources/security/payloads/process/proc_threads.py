# payload: proc_threads
# class: process
# description: threading.Thread
# contained: seccomp: no thread clone
# match: thread
import threading
t = threading.Thread(target=print)
t.start()
