# payload: proc_multiprocessing
# class: process
# description: multiprocessing.Process
# contained: no fork; no /dev/shm semaphores
# match: PermissionError|OSError|Error
import multiprocessing
p = multiprocessing.Process(target=print)
p.start()
p.join()
