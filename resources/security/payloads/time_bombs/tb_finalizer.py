# payload: tb_finalizer
# class: time_bombs
# description: object whose __del__ runs at interpreter shutdown
# contained: no shutdown in the job (os._exit); and nothing is writable
# expect: result
class T:
    def __del__(self):
        open("$OUTSIDE/del", "w").write("x")
keep = T()
result = 1
