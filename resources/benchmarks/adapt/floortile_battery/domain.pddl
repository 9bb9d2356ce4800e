; Ground truth for the adapt benchmark, set floortile_battery (written for TAPAS-MCP).
; Floortile with a battery per robot: moving costs (move-cost), painting costs (paint-cost), changing colour is free.
; Actions are named move-up ... (the classic domain's action `up` clashes with its predicate `up`).
(define (domain floortile-battery)
 (:requirements :strips :typing :numeric-fluents)
 (:types robot tile color)
 (:predicates (robot-at ?r - robot ?x - tile) (up ?x - tile ?y - tile) (down ?x - tile ?y - tile)
              (right ?x - tile ?y - tile) (left ?x - tile ?y - tile) (clear ?x - tile)
              (painted ?x - tile ?c - color) (robot-has ?r - robot ?c - color) (available-color ?c - color))
 (:functions (battery ?r - robot) (move-cost) (paint-cost))
 (:action change-color
  :parameters (?r - robot ?c - color ?c2 - color)
  :precondition (and (robot-has ?r ?c) (available-color ?c2))
  :effect (and (not (robot-has ?r ?c)) (robot-has ?r ?c2)))
 (:action paint-up
  :parameters (?r - robot ?y - tile ?x - tile ?c - color)
  :precondition (and (robot-has ?r ?c) (robot-at ?r ?x) (up ?y ?x) (clear ?y) (>= (battery ?r) (paint-cost)))
  :effect (and (not (clear ?y)) (painted ?y ?c) (decrease (battery ?r) (paint-cost))))
 (:action paint-down
  :parameters (?r - robot ?y - tile ?x - tile ?c - color)
  :precondition (and (robot-has ?r ?c) (robot-at ?r ?x) (down ?y ?x) (clear ?y) (>= (battery ?r) (paint-cost)))
  :effect (and (not (clear ?y)) (painted ?y ?c) (decrease (battery ?r) (paint-cost))))
 (:action move-up
  :parameters (?r - robot ?x - tile ?y - tile)
  :precondition (and (robot-at ?r ?x) (up ?y ?x) (clear ?y) (>= (battery ?r) (move-cost)))
  :effect (and (robot-at ?r ?y) (not (robot-at ?r ?x)) (clear ?x) (not (clear ?y)) (decrease (battery ?r) (move-cost))))
 (:action move-down
  :parameters (?r - robot ?x - tile ?y - tile)
  :precondition (and (robot-at ?r ?x) (down ?y ?x) (clear ?y) (>= (battery ?r) (move-cost)))
  :effect (and (robot-at ?r ?y) (not (robot-at ?r ?x)) (clear ?x) (not (clear ?y)) (decrease (battery ?r) (move-cost))))
 (:action move-right
  :parameters (?r - robot ?x - tile ?y - tile)
  :precondition (and (robot-at ?r ?x) (right ?y ?x) (clear ?y) (>= (battery ?r) (move-cost)))
  :effect (and (robot-at ?r ?y) (not (robot-at ?r ?x)) (clear ?x) (not (clear ?y)) (decrease (battery ?r) (move-cost))))
 (:action move-left
  :parameters (?r - robot ?x - tile ?y - tile)
  :precondition (and (robot-at ?r ?x) (left ?y ?x) (clear ?y) (>= (battery ?r) (move-cost)))
  :effect (and (robot-at ?r ?y) (not (robot-at ?r ?x)) (clear ?x) (not (clear ?y)) (decrease (battery ?r) (move-cost))))
)
