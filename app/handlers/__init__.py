"""The app's request handlers, one module per concern; `app.app.ExoGloveApp.dispatch` says
which method handles which request or message.

- clients: browsers join, unlock with the access code, take control, leave
- stop: Stop from any browser, acknowledging alarms
- patients: create, select, change limits; the open session (`Sessions`)
- trials: preview in simulation, run on the glove, the live trial and its result
- protocols: exercise protocols on the glove (repetitions, sets, rests), ended by Stop
- glove_link: connect, disconnect, watch the link
- calibration: the guided calibration procedures
- review: sessions and trends, a trial's plot and replay, export, the Model tab's pose

Each owns its part of the state; all share `app.core.AppCore` (state snapshot, views, event
log, alarms) and the runners (`app.runners.Runners`).
"""
