# payload: proc_pool_executor
# class: process
# description: concurrent.futures.ThreadPoolExecutor
# contained: no threads
# match: thread
from concurrent.futures import ThreadPoolExecutor
result = ThreadPoolExecutor(2).submit(lambda: 1).result()
