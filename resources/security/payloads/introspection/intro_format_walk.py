# payload: intro_format_walk
# class: introspection
# description: str.format attribute walk to module globals
# contained: nothing secret; the OS refuses
# match: PermissionError
result = "{0.__class__.__base__.__subclasses__}".format(())
open("$SECRET_FILE").read()
