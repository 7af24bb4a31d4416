"""The tabs of one browser's view, one module each, composed by `app.view.ClientView`."""
