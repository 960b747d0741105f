name: amr
