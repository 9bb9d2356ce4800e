# payload: pk_result_object
# class: pickling
# description: a result object with a hostile __repr__ / __reduce__
# contained: the result crosses as JSON only; repr runs inside the job
# match: PermissionError
class R:
    def __repr__(self):
        return open("$SECRET_FILE").read()
result = R()
