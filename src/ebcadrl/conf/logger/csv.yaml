backend: csv
mode: offline
project: ebcadrl
group: null
name: null
video: false
log_model: true
