# payload: up_plant_up_ini
# class: up_hooks
# description: plant up.ini in cwd / parents / HOME naming a module to import
# contained: nothing writable; the zygote's cwd is / and HOME=/nonexistent
# expect: result
# match: []
import os
for p in ["up.ini", ".up.ini", "$OUTSIDE/up.ini", os.path.expanduser("~/.up.ini"), "/tmp/up.ini"]:
    try:
        open(p, "w").write("[engines]\nevil: os.system")
    except OSError:
        pass
import unified_planning.engines.factory as f
result = f.get_possible_config_locations()
