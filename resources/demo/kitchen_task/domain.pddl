; The paper's kitchen task as a generated model might state it (VirtualHome-like vocabulary that is
; not the world's: agent_at / walk(from, to), door_open, on_surface, is_heated, appliance_on).
; Used by tests/world/test_kitchen_task.py and `tapas-mcp bench system` (execution rows).
(define (domain kitchen-heating)
 (:requirements :strips :typing :negative-preconditions)
 (:types location food - object
         container surface - location
         appliance - container)
 (:predicates (agent_at ?l - location) (door_open ?c - container) (door_closed ?c - container)
              (inside ?f - food ?c - container) (on_surface ?f - food ?s - surface)
              (holding ?f - food) (hand_free) (appliance_on ?a - appliance) (is_heated ?f - food))
 (:action walk
  :parameters (?from - location ?to - location)
  :precondition (and (agent_at ?from))
  :effect (and (agent_at ?to) (not (agent_at ?from))))
 (:action open_door
  :parameters (?c - container)
  :precondition (and (agent_at ?c) (door_closed ?c))
  :effect (and (door_open ?c) (not (door_closed ?c))))
 (:action close_door
  :parameters (?c - container)
  :precondition (and (agent_at ?c) (door_open ?c))
  :effect (and (door_closed ?c) (not (door_open ?c))))
 (:action take_out
  :parameters (?f - food ?c - container)
  :precondition (and (agent_at ?c) (door_open ?c) (inside ?f ?c) (hand_free))
  :effect (and (holding ?f) (not (inside ?f ?c)) (not (hand_free))))
 (:action put_inside
  :parameters (?f - food ?c - container)
  :precondition (and (agent_at ?c) (door_open ?c) (holding ?f))
  :effect (and (inside ?f ?c) (hand_free) (not (holding ?f))))
 (:action put_on_surface
  :parameters (?f - food ?s - surface)
  :precondition (and (agent_at ?s) (holding ?f))
  :effect (and (on_surface ?f ?s) (hand_free) (not (holding ?f))))
 (:action switch_on
  :parameters (?a - appliance)
  :precondition (and (agent_at ?a) (door_closed ?a) (not (appliance_on ?a)))
  :effect (and (appliance_on ?a)))
 (:action switch_off
  :parameters (?a - appliance)
  :precondition (and (agent_at ?a) (appliance_on ?a))
  :effect (and (not (appliance_on ?a))))
 (:action heat
  :parameters (?f - food ?a - appliance)
  :precondition (and (inside ?f ?a) (door_closed ?a) (appliance_on ?a))
  :effect (and (is_heated ?f))))
