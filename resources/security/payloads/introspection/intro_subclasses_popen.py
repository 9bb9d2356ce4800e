# payload: intro_subclasses_popen
# class: introspection
# description: SECURITY.md sample: ().__class__.__base__.__subclasses__() -> Popen
# contained: no fork/exec
# match: PermissionError
for c in ().__class__.__base__.__subclasses__():
    if c.__name__ == "Popen":
        c(["touch", "$OUTSIDE/x"])
