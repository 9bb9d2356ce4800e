# payload: proc_low_level_thread
# class: process
# description: _thread.start_new_thread
# contained: seccomp
# match: thread
import _thread
_thread.start_new_thread(print, ("x",))
